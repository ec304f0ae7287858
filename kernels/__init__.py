"""Warp kernels (CPU and CUDA) for point-cloud processing, PCL-style.

One algorithm per module, its parameters in one frozen dataclass with units and
PCL's names and defaults. Every callable takes numpy arrays (or Warp arrays),
keeps its device buffers between calls of similar size, and returns numpy. The
one-shot functions' engines are per device and thread (``_arrays.ThreadEngines``); an
engine object (``NormalEstimation``, ``SeamExtractor``'s own) serves one thread at a time.

- :mod:`~weldseam.kernels.voxel_grid`: ``VoxelGrid`` / ``voxel_downsample``
- :mod:`~weldseam.kernels.radius_search`: ``CentroidShift``, ``nearest_neighbor``, ``radius_count``, ``ring_mean``
- :mod:`~weldseam.kernels.label_proximity`: ``LabelProximity``
- :mod:`~weldseam.kernels.facing_search`: ``FacingSearch`` (nearest across and centroid shift along, two halves)
- :mod:`~weldseam.kernels.plane_fit`: ``PlaneFit`` (band refit and noise scale of a plane)
- :mod:`~weldseam.kernels.plane_height`: ``PlaneHeight`` (height classes above a plane)
- :mod:`~weldseam.kernels.normals`: ``NormalEstimation`` / ``estimate_normals``
- :mod:`~weldseam.kernels.edges`: ``OrganizedEdgeDetection`` / ``detect_edges``
- :mod:`~weldseam.kernels.concave_creases`: ``ConcaveCreases`` / ``concave_creases`` (edges that fold inwards)
- :mod:`~weldseam.kernels.ransac`: ``fit_plane``, ``fit_sphere``, ``fit_cylinder``
- :mod:`~weldseam.kernels.clustering`: ``EuclideanClusterExtraction`` / ``euclidean_clusters``
- :mod:`~weldseam.kernels.organized_components`: ``OrganizedConnectedComponents`` / ``organized_components``
- :mod:`~weldseam.kernels.local_fit`: ``LocalPlaneFit`` / ``local_plane_residual``
- :mod:`~weldseam.kernels.line_filter`: ``LineFilter`` / ``line_means``
- :mod:`~weldseam.kernels.spanning_tree`: ``SpanningTree`` / ``minimum_spanning_tree``
- :mod:`~weldseam.kernels.zbuffer`: ``ZBuffer`` (a virtual camera's first surface, one-pixel hole fill)

Devices: ``"cpu"``, ``"cuda"``/``"cuda:N"`` or ``None`` (the first GPU if any).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from weldseam.lazy import lazy_exports

# Public name -> defining module. Imported lazily (PEP 562) so that importing
# weldseam.apps.bench, e.g. for `weldseam --help`, does not start Warp.
_EXPORTS = {
    "ClusterParams": "clustering", "ClusterResult": "clustering", "EuclideanClusterExtraction": "clustering",
    "euclidean_clusters": "clustering",
    "cuda_available": "device", "resolve_device": "device",
    "EDGELABEL_HIGH_CURVATURE": "edges", "EDGELABEL_NAN_BOUNDARY": "edges", "EDGELABEL_OCCLUDED": "edges",
    "EDGELABEL_OCCLUDING": "edges", "EDGELABEL_RGB_CANNY": "edges", "EdgeParams": "edges", "EdgeResult": "edges",
    "OrganizedEdgeDetection": "edges", "detect_edges": "edges",
    "ConcaveCreases": "concave_creases", "concave_creases": "concave_creases",
    "LabelProximity": "label_proximity", "FacingSearch": "facing_search", "FacingResult": "facing_search",
    "PlaneFit": "plane_fit", "PlaneHeight": "plane_height", "PlaneHeightParams": "plane_height",
    "LineFilter": "line_filter", "LineFilterParams": "line_filter", "line_means": "line_filter",
    "LocalFitParams": "local_fit", "LocalFitResult": "local_fit", "LocalPlaneFit": "local_fit",
    "local_plane_residual": "local_fit",
    "NormalEstimation": "normals", "NormalParams": "normals", "NormalResult": "normals",
    "estimate_normals": "normals",
    "CentroidShift": "radius_search", "CentroidShiftParams": "radius_search",
    "CentroidShiftResult": "radius_search", "centroid_shift": "radius_search", "nearest_neighbor": "radius_search", "radius_count": "radius_search",
    "ring_mean": "radius_search",
    "RansacParams": "ransac", "RansacResult": "ransac", "fit_cylinder": "ransac", "fit_plane": "ransac",
    "fit_sphere": "ransac",
    "SpanningTree": "spanning_tree", "minimum_spanning_tree": "spanning_tree",
    "ZBuffer": "zbuffer",
    "VoxelGrid": "voxel_grid", "VoxelGridParams": "voxel_grid", "VoxelResult": "voxel_grid",
    "voxel_downsample": "voxel_grid",
}


# This function shares its module's name: bound eagerly (the module is Warp-free,
# its kernels live in _organized_kernels), or importing the submodule would shadow it.
from weldseam.kernels.organized_components import (OrganizedComponentParams, OrganizedComponentResult,  # noqa: E402
                                                   OrganizedConnectedComponents, organized_components)


__getattr__, __dir__ = lazy_exports(__name__, {name: f"weldseam.kernels.{m}" for name, m in _EXPORTS.items()})


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from weldseam.kernels.clustering import (ClusterParams, ClusterResult, EuclideanClusterExtraction,
                                             euclidean_clusters)
    from weldseam.kernels.concave_creases import ConcaveCreases, concave_creases
    from weldseam.kernels.device import cuda_available, resolve_device
    from weldseam.kernels.edges import (EDGELABEL_HIGH_CURVATURE, EDGELABEL_NAN_BOUNDARY, EDGELABEL_OCCLUDED,
                                        EDGELABEL_OCCLUDING, EDGELABEL_RGB_CANNY, EdgeParams, EdgeResult,
                                        OrganizedEdgeDetection, detect_edges)
    from weldseam.kernels.facing_search import FacingResult, FacingSearch
    from weldseam.kernels.label_proximity import LabelProximity
    from weldseam.kernels.plane_fit import PlaneFit
    from weldseam.kernels.plane_height import PlaneHeight, PlaneHeightParams
    from weldseam.kernels.line_filter import LineFilter, LineFilterParams, line_means
    from weldseam.kernels.local_fit import LocalFitParams, LocalFitResult, LocalPlaneFit, local_plane_residual
    from weldseam.kernels.normals import NormalEstimation, NormalParams, NormalResult, estimate_normals
    from weldseam.kernels.radius_search import (CentroidShift, CentroidShiftParams, CentroidShiftResult,
                                                centroid_shift, nearest_neighbor, radius_count, ring_mean)
    from weldseam.kernels.ransac import RansacParams, RansacResult, fit_cylinder, fit_plane, fit_sphere
    from weldseam.kernels.spanning_tree import SpanningTree, minimum_spanning_tree
    from weldseam.kernels.zbuffer import ZBuffer
    from weldseam.kernels.voxel_grid import VoxelGrid, VoxelGridParams, VoxelResult, voxel_downsample

__all__ = [
    "CentroidShift", "CentroidShiftParams", "CentroidShiftResult", "ClusterParams", "ClusterResult", "ConcaveCreases",
    "EDGELABEL_HIGH_CURVATURE", "EDGELABEL_NAN_BOUNDARY", "EDGELABEL_OCCLUDED", "EDGELABEL_OCCLUDING",
    "EDGELABEL_RGB_CANNY", "EdgeParams", "EdgeResult", "EuclideanClusterExtraction", "LabelProximity", "LineFilter",
    "LineFilterParams", "LocalFitParams", "LocalFitResult", "LocalPlaneFit", "NormalEstimation",
    "NormalParams", "NormalResult", "OrganizedComponentParams", "OrganizedComponentResult",
    "OrganizedConnectedComponents", "OrganizedEdgeDetection", "PlaneFit", "PlaneHeight", "PlaneHeightParams",
    "RansacParams", "RansacResult", "SpanningTree", "VoxelGrid",
    "VoxelGridParams", "VoxelResult", "ZBuffer", "centroid_shift", "cuda_available", "detect_edges", "estimate_normals", "euclidean_clusters",
    "fit_cylinder", "fit_plane", "fit_sphere", "line_means", "local_plane_residual", "minimum_spanning_tree", "nearest_neighbor", "organized_components", "radius_count",
    "concave_creases", "resolve_device", "ring_mean", "voxel_downsample",
]
