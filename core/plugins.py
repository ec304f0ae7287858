"""What a higher layer provides to a lower one, found by name in the package metadata.

A lower package must not import the packages above it (docs/architecture.md), yet
``read_cloud`` reads recordings and the graph runtime starts nodes. They find those
through entry points that the application's ``pyproject.toml`` declares
(``[project.entry-points."weldseam.cloud_readers"]``, ``"weldseam.node_types"``), the
way setuptools plugins work: nothing is imported until it is used. Only weldseam's
own distribution is read: scanning every installed one costs 0.2-0.4 s, which each
node process would pay.
"""

from __future__ import annotations

from typing import Any

DISTRIBUTION = "weldseam"


def entry_points(group: str) -> dict[str, Any]:
    """name -> entry point of ``group`` in weldseam's metadata (empty where the install predates it)."""
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        found = distribution(DISTRIBUTION).entry_points
    except PackageNotFoundError:  # run from a source tree that was never installed
        return {}
    return {ep.name: ep for ep in found if ep.group == group}
