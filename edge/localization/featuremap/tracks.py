"""Multi-view tracks: connected components of the verified pairwise matches.

Keypoints are numbered globally (``offset[view] + index``); every verified match is an
edge and a track is a connected component (``scipy.sparse.csgraph``). A component that
holds two keypoints of one view is inconsistent (two different image points cannot be
one 3D point) and is dropped whole.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def build_tracks(
    n_keypoints: list[int], matches: dict[tuple[int, int], np.ndarray], min_length: int = 2
) -> list[np.ndarray]:
    """Tracks as arrays of ``(view, keypoint)`` rows (L×2 int64), L ≥ ``min_length``.

    ``n_keypoints``: keypoints per view; ``matches[(i, j)]``: M×2 keypoint indices.
    """
    offsets = np.concatenate([[0], np.cumsum(n_keypoints)]).astype(np.int64)
    total = int(offsets[-1])
    rows, cols = [], []
    for (i, j), m in matches.items():
        if len(m):
            rows.append(offsets[i] + m[:, 0])
            cols.append(offsets[j] + m[:, 1])
    if not rows:
        return []
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(total, total))
    _, labels = connected_components(graph, directed=False)
    used = np.unique(np.concatenate([r, c]))
    view_of = np.searchsorted(offsets, used, side="right") - 1
    order = np.argsort(labels[used], kind="stable")
    used, view_of = used[order], view_of[order]
    lab = labels[used]
    cuts = np.flatnonzero(np.diff(lab)) + 1
    tracks = []
    for nodes, views in zip(np.split(used, cuts), np.split(view_of, cuts)):
        if len(nodes) < min_length or len(np.unique(views)) != len(views):
            continue
        tracks.append(np.stack([views, nodes - offsets[views]], axis=1))
    return tracks
