"""Device buffers that survive between frames, and host<->device conversion.

Frames stream: every call of a kernel object sees an input of about the same
size as the last one. :class:`BufferCache` keeps one grow-only allocation per
name and hands out views of the requested length, so a steady stream allocates
nothing after its first frame.

Warp's CPU backend runs a launch on one thread, paying a few nanoseconds per
thread index; its CUDA backend wants one thread per element. Kernels therefore
take a ``chunk`` argument: thread ``t`` handles elements ``[t*chunk, (t+1)*chunk)``
(``_funcs.chunk_span``).
:class:`ChunkedEngine` picks ``chunk = n`` on the CPU (one tight loop) and a
small chunk on CUDA; the per-element work, and so the result, is the same.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels.device import warp


class BufferCache:
    """Grow-only named device arrays on one Warp device.

    ``get(name, n, dtype)`` returns a length-``n`` view of a buffer whose capacity
    only grows (by at least 1.5x, so a slowly growing stream reallocates rarely).
    The contents of a view are undefined unless the caller fills it.
    """

    def __init__(self, device: str):
        self.device = device
        self._arrays: dict[str, Any] = {}
        self._views: dict[tuple[str, int], Any] = {}

    def get(self, name: str, n: int, dtype: Any) -> Any:
        wp = warp()
        n = int(n)
        dtype = {float: wp.float32, int: wp.int32, bool: wp.bool}.get(dtype, dtype)
        view = self._views.get((name, n))
        if view is not None and view.dtype == dtype:
            return view
        arr = self._arrays.get(name)
        if arr is None or arr.dtype != dtype or arr.shape[0] < max(n, 1):
            grow = arr is not None and arr.dtype == dtype
            cap = max(n, int(arr.shape[0] * 1.5) + 1) if grow else max(n, 1)
            arr = wp.empty(cap, dtype=dtype, device=self.device)
            self._arrays[name] = arr
            self._views = {k: v for k, v in self._views.items() if k[0] != name}
        view = arr[:n] if n < arr.shape[0] else arr
        if len(self._views) > 256:
            self._views.clear()
        self._views[(name, n)] = view
        return view

    def zeros(self, name: str, n: int, dtype: Any) -> Any:
        arr = self.get(name, n, dtype)
        arr.zero_()
        return arr

    def full(self, name: str, n: int, dtype: Any, value: Any) -> Any:
        arr = self.get(name, n, dtype)
        arr.fill_(value)
        return arr

    @property
    def nbytes(self) -> int:
        return sum(a.capacity for a in self._arrays.values())


def chunk_size(device: str, n: int, gpu_chunk: int = 1) -> int:
    """Elements per thread: all of them on the CPU, ``gpu_chunk`` on CUDA."""
    return max(1, int(n)) if device == "cpu" else max(1, int(gpu_chunk))


class ChunkedEngine:
    """Base of the kernel modules' engines: a device, its launch plan and its buffers.

    ``parallel`` picks the CUDA launch plan (default: on CUDA devices only; tests
    force it on the CPU to check the CUDA plan without a GPU). ``_launch`` runs
    ``kernel(*inputs, n, chunk)`` with the plan's chunk size.
    """

    def __init__(self, device: str, parallel: bool | None = None):
        self.device = device
        self.parallel = device != "cpu" if parallel is None else parallel
        self.cache = BufferCache(device)
        self._recorded: dict[tuple, tuple[Any, list]] = {}

    def _launch(self, kernel: Any, n: int, inputs: list, gpu_chunk: int = 1) -> None:
        if n <= 0:
            return
        chunk = chunk_size("cuda" if self.parallel else self.device, n, gpu_chunk)
        self._replay(kernel, (n + chunk - 1) // chunk, [*inputs, int(n), chunk])

    def _launch_single(self, kernel: Any, inputs: list) -> None:
        """``kernel(*inputs)`` on one thread (a sequential pass, a reset of a few counters)."""
        self._replay(kernel, 1, list(inputs))

    def _replay(self, kernel: Any, dim: int, args: list) -> None:
        if self.device != "cpu":
            warp().launch(kernel, dim=dim, inputs=args, device=self.device)
            return
        # On the CPU, Warp's per-launch packing of every argument is most of a small launch's
        # cost (~85 us for ten arguments on this VM, the kernel itself often less). A recorded
        # launch per kernel and dim is replayed with only the arguments that changed repacked.
        key = (kernel, dim)
        rec = self._recorded.get(key)
        if rec is None or len(rec[1]) != len(args):
            cmd = warp().launch(kernel, dim=dim, inputs=args, device=self.device, record_cmd=True)
            if len(self._recorded) > 512:
                self._recorded.clear()
            self._recorded[key] = (cmd, args)
        else:
            cmd, last = rec
            for i, a in enumerate(args):
                if not _same_argument(a, last[i]):
                    cmd.set_param_at_index(i, a)
                    last[i] = a
        cmd.launch()


def _same_argument(a: Any, b: Any) -> bool:
    """Whether a recorded launch's packed argument ``b`` already stands for ``a``: the same
    array object (its pointer and shape are fixed), or an equal Python scalar. Anything else
    (a struct, whose fields may have changed in place; Warp scalar and vector values) is
    packed again."""
    kind = type(a)
    if kind in (int, float, bool):
        return type(b) is kind and a == b
    return a is b and kind.__module__.startswith("warp") and hasattr(a, "ptr")


def as_points(points: Any, what: str = "points") -> np.ndarray | Any:
    """Check an ``N x 3`` cloud; numpy input becomes contiguous float32.

    A ``wp.array`` of ``vec3`` (or ``N x 3`` float32) passes through untouched.
    """
    if is_warp_array(points):
        return points
    pts = np.asarray(points)
    if pts.ndim == 3 and pts.shape[-1] == 3:
        pts = pts.reshape(-1, 3)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{what} must be N x 3, got shape {pts.shape}")
    return np.ascontiguousarray(pts, dtype=np.float32)


def as_organized(points: Any, what: str = "points") -> np.ndarray:
    pts = points.numpy() if is_warp_array(points) else np.asarray(points)
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise InputError(f"{what} must be an organized H x W x 3 cloud, got shape {pts.shape}")
    return np.ascontiguousarray(pts, dtype=np.float32)


def is_warp_array(x: Any) -> bool:
    return type(x).__module__.startswith("warp") and hasattr(x, "device") and hasattr(x, "numpy")


def to_device(cache: BufferCache, name: str, host: Any, dtype: Any) -> Any:
    """A device array of ``host`` rows with ``dtype`` (e.g. ``wp.vec3``).

    On the CPU device numpy memory is wrapped without a copy; on CUDA it goes into
    the cached buffer ``name``. A Warp array already on the device passes through.
    """
    wp = warp()
    if is_warp_array(host):
        if str(host.device) == cache.device and host.dtype == dtype:
            return host
        host = host.numpy()
    n = host.shape[0]
    if cache.device == "cpu":
        return wp.array(host, dtype=dtype, device="cpu", copy=False)
    out = cache.get(name, n, dtype)
    if n:
        wp.copy(out, wp.array(host, dtype=dtype, device="cpu", copy=False))
    return out


def to_host(arr: Any, n: int | None = None) -> np.ndarray:
    """A numpy copy (never a view of a cached buffer) of the first ``n`` rows."""
    a = arr if n is None or n == arr.shape[0] else arr[:n]
    return np.array(a.numpy(), copy=True)


class ThreadEngines:
    """A kernel module's shared engines, ``device -> engine``, one set per thread.

    The one-shot functions (``nearest_neighbor``, ``organized_components``, ...) keep an
    engine per device so that a stream of calls reuses its buffers; two threads calling
    one engine would overwrite each other's buffers between a launch and its readback (two
    extractors, one per camera, in one process). Each thread therefore gets its own
    engines: ``get(device)`` and ``[device] = engine`` act on the calling thread's."""

    def __init__(self) -> None:
        self._local = threading.local()

    def _engines(self) -> dict[str, Any]:
        engines = getattr(self._local, "engines", None)
        if engines is None:
            engines = self._local.engines = {}
        return engines

    def get(self, device: str) -> Any:
        return self._engines().get(device)

    def __setitem__(self, device: str, engine: Any) -> None:
        self._engines()[device] = engine
