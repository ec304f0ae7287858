"""The seam pipeline: from a depth frame to seam points and an ordered weld path.

    >>> from weldseam.seam import SeamExtractor
    >>> result = SeamExtractor()(frame)          # frame: weldseam.cloud.Frame
    >>> result.status, result.path.shape

The names below load on first use (PEP 562): ``weldseam --help`` imports
``weldseam.seam.cli`` and with it this package, and must not pay for Warp.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from weldseam.lazy import lazy_exports

_EXPORTS = {
    "weldseam.seam.metrics": ("SeamScore", "score_seam"),
    "weldseam.seam.params": ("SeamParams", "load_params"),
    "weldseam.seam.pipeline": ("SeamExtractor", "SeamResult"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = ["SeamExtractor", "SeamParams", "SeamResult", "SeamScore", "load_params", "score_seam"]

__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

if TYPE_CHECKING:  # for type checkers and IDEs
    from weldseam.seam.metrics import SeamScore, score_seam  # noqa: F401
    from weldseam.seam.params import SeamParams, load_params  # noqa: F401
    from weldseam.seam.pipeline import SeamExtractor, SeamResult  # noqa: F401
