"""Numba kernels of the information map (paper eq. 8-15, 19), by concern.

| module | what | oracle (``tests/reference.py``) |
|---|---|---|
| ``_types`` | the named bundles :class:`Scene`, :class:`Relief`, :class:`Params`, :class:`MapState` | — |
| ``_horizons`` | max-mip pyramid, near/far horizons per sector | ``bilinear`` |
| ``_los`` | exact line of sight (horizons, ladder, mip walk) | ``line_of_sight_clear`` |
| ``_bound`` | Cramér-Rao bound of a 3 x 3 information matrix | ``bound`` |
| ``_weight`` | the incidence weight as a polynomial in cos α | ``exp(-α²/2σ_k²)`` |
| ``_footprint`` | frustum footprint and row spans; segment cost boxes | ``observed`` (every cell) |
| ``_walk`` | the per-view walk, written once (index buffer per row) | ``observed``, ``information`` |
| ``_map`` | commits, gains, sparse observation lists | ``information``, ``gain`` |
| ``_tree`` | leaf gains of a planning tree with shared prefixes | per-sequence scoring |

Everything here works on plain arrays and named bundles; the public, documented entry
point is :class:`fisherview.information.InformationMap`.
"""

from ._cache import invalidate_stale_cache

invalidate_stale_cache()  # before the kernels below load their compiled code

from ._bound import _G, _eig_series, _g_of_r, bound_e_select, bound_from_info  # noqa: E402
from ._footprint import ZBLOCK, build_roi_elevation_blocks, footprint, row_span, segment_boxes  # noqa: E402
from ._horizons import FAR_RADIUS_M, HORIZON_RADIUS, HQ, N_SECTORS, build_occlusion_tables, horizon_tables  # noqa: E402
from ._los import (cell_clear, clear_from_tables, ladder_clear, line_of_sight_clear, ray_sector, relief_of,  # noqa: E402
                   segment_clear, view_zclear)
from ._map import (add_from_observations, add_views, collect_observations, count_observations, gains_from_observations,  # noqa: E402
                   gains_sets, gains_single, observation_weights, pair_gains_from_observations, view_boxes, boxes_disjoint)
from ._scene import build_scene, roi_window  # noqa: E402
from ._tree import TreeWork, balance_units, leaf_segment_ids, tree_gains, tree_gains_by_sequences  # noqa: E402
from ._types import CRITERIA, JIT, W_DEG, MapState, Params, Relief, Scene, make_params  # noqa: E402
from ._walk import cell_info, observe_row, view_begin, visible_row, walk_buffers  # noqa: E402
from ._weight import _estrin_np, weight_series  # noqa: E402

__all__ = [
    "Scene", "Relief", "Params", "MapState", "TreeWork", "make_params", "build_scene", "roi_window", "CRITERIA", "JIT",
    "W_DEG", "ZBLOCK", "FAR_RADIUS_M", "HORIZON_RADIUS", "HQ", "N_SECTORS",
    "build_occlusion_tables", "horizon_tables", "build_roi_elevation_blocks",
    "ray_sector", "relief_of", "clear_from_tables", "line_of_sight_clear", "ladder_clear", "segment_clear", "cell_clear", "view_zclear",
    "bound_from_info", "bound_e_select", "weight_series", "footprint", "row_span", "segment_boxes",
    "observe_row", "cell_info", "walk_buffers", "view_begin", "visible_row",
    "gains_single", "gains_sets", "add_views", "observation_weights", "count_observations", "collect_observations",
    "gains_from_observations", "pair_gains_from_observations", "view_boxes", "boxes_disjoint", "add_from_observations", "tree_gains", "tree_gains_by_sequences", "balance_units", "leaf_segment_ids",
    "_G", "_eig_series", "_g_of_r", "_estrin_np",
]
