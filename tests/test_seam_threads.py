"""Two extractors in two threads of one process (a cell PC with two cameras) each get their own seam."""

from __future__ import annotations

import threading

import numpy as np

from weldseam.seam import SeamExtractor
from weldseam.sim import render_scene


def test_two_extractors_in_two_threads_give_what_each_gives_alone():
    frames = [render_scene(f, seed=100, camera="kinect_v2").frame for f in ("paper_straight", "plates_curved")]
    alone = [SeamExtractor()(frame) for frame in frames]
    assert all(r.ok for r in alone)
    results: dict[int, list] = {0: [], 1: []}
    start = threading.Barrier(2)

    def camera(k: int) -> None:
        extractor = SeamExtractor()
        start.wait()
        for _ in range(4):
            results[k].append(extractor(frames[k]))

    threads = [threading.Thread(target=camera, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    for k in (0, 1):
        assert len(results[k]) == 4
        for r in results[k]:
            # The module-level engines of the one-shot kernel functions are per thread: without
            # that, one thread's buffers were overwritten by the other's between launch and
            # readback and the paths came out different (3 of 6 frames on each camera).
            assert r.status == alone[k].status
            assert np.array_equal(r.path, alone[k].path)
            assert np.array_equal(r.seam_points, alone[k].seam_points)
