"""The Euclidean minimum spanning tree kernel against Kruskal's algorithm (union-find, in this file)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from weldseam.errors import InputError
from weldseam.kernels import minimum_spanning_tree


def _kruskal(nodes: np.ndarray) -> tuple[float, set[frozenset]]:
    """Total length and edge set of a minimum spanning tree: every pair sorted by length, an
    edge kept where it joins two pieces (a different algorithm from the kernel's Prim)."""
    m = len(nodes)
    root = list(range(m))

    def find(i: int) -> int:
        while root[i] != i:
            root[i] = root[root[i]]
            i = root[i]
        return i

    pairs = sorted(itertools.combinations(range(m), 2), key=lambda e: float(np.linalg.norm(nodes[e[0]] - nodes[e[1]])))
    total, edges = 0.0, set()
    for i, j in pairs:
        ri, rj = find(i), find(j)
        if ri != rj:
            root[ri] = rj
            total += float(np.linalg.norm(nodes[i] - nodes[j]))
            edges.add(frozenset((i, j)))
    return total, edges


def _tree_edges(parent: np.ndarray) -> set[frozenset]:
    return {frozenset((i, int(p))) for i, p in enumerate(parent) if p >= 0}


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=pytest.mark.cuda)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_tree_is_the_one_kruskal_finds(device, seed):
    rng = np.random.default_rng(seed)
    # A noisy curve with a stray cluster beside it: the shape the weld path's samples have.
    t = np.sort(rng.random(120)) * 0.2
    curve = np.c_[t, 0.02 * np.sin(t * 30), 1.0 + 0.001 * rng.standard_normal(120)]
    nodes = np.concatenate([curve, [0.05, 0.06, 1.0] + 0.003 * rng.standard_normal((15, 3))])
    parent, length = minimum_spanning_tree(nodes, device=device)
    total, edges = _kruskal(nodes)
    assert parent[0] == -1 and length[0] == 0.0
    assert (parent[1:] >= 0).all()
    assert _tree_edges(parent) == edges  # distinct lengths: the tree is unique
    np.testing.assert_allclose(length[1:], np.linalg.norm(nodes[1:] - nodes[parent[1:]], axis=1), rtol=1e-12)
    assert abs(length.sum() - total) < 1e-12


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=pytest.mark.cuda)])
def test_equal_lengths_still_give_a_minimum_tree(device):
    # A 2 mm lattice (voxel centres): many edges of exactly the same length.
    g = np.stack(np.meshgrid(np.arange(6), np.arange(5), np.arange(2), indexing="ij"), -1).reshape(-1, 3) * 0.002
    parent, length = minimum_spanning_tree(g.astype(np.float64), device=device)
    total, _ = _kruskal(g)
    assert len(_tree_edges(parent)) == len(g) - 1
    assert abs(length.sum() - total) < 1e-12


def test_one_node_and_none():
    parent, length = minimum_spanning_tree(np.zeros((1, 3)))
    assert parent.tolist() == [-1] and length.tolist() == [0.0]
    parent, length = minimum_spanning_tree(np.zeros((0, 3)))
    assert len(parent) == 0 and len(length) == 0


def test_bad_nodes_are_refused():
    with pytest.raises(InputError, match="m x 3"):
        minimum_spanning_tree(np.zeros((4, 2)))
    with pytest.raises(InputError, match="finite"):
        minimum_spanning_tree(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
