"""The kernel host: what every OpenCL solver and the renderer share.

- Kernels with named, typed arguments. Programs are built with -cl-kernel-arg-info, so the
  host reads each kernel's own argument names and types and binds arguments by name:
  a missing, extra or misspelt argument is an error, never a silent misorder.
- One launch loop for reductions (`reduce_rows`): the work-item space is rows of
  power-of-two blocks of items (a solve is one row per boundary condition, a render one
  row per pixel); each launch covers an aligned power-of-two block, so the device's
  work-group trees and the host's merges build the canonical pairwise tree of every row
  (docs/method.md §4). Launch sizes adapt to the device (progress, Ctrl-C) without
  changing a bit of the result.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from fpi_cl.errors import UserError
from fpi_cl.model import records
from fpi_cl.model.records import CHUNK, pow2_at_least, pow2_at_most

# Launch sizes adapt to keep each launch short (progress, Ctrl-C) but large enough to
# fill the device; results do not depend on them.
FIRST_LAUNCH_ITEMS = 1 << 10
MAX_LAUNCH_ITEMS = 1 << 22
LAUNCH_SECONDS = (0.1, 0.8)
RECORD_BYTES = 8 * records.WORDS

_SCALARS = {"char": np.int8, "uchar": np.uint8, "short": np.int16, "ushort": np.uint16,
            "int": np.int32, "uint": np.uint32, "long": np.int64, "ulong": np.uint64,
            "float": np.float32, "double": np.float64}


class NamedKernel:
    """A cl.Kernel called with keyword arguments named as in its OpenCL signature. Scalars
    are converted to the declared type (`real` is the build's precision), 3-vectors to
    real4 (a 4th component w via (v, w) pairs), None to a null buffer."""

    def __init__(self, host: "KernelHost", kernel, name: str):
        cl = host.cl
        self.host, self.kernel, self.name = host, kernel, name
        info = cl.kernel_arg_info
        self.args = []
        for i in range(kernel.num_args):
            self.args.append((kernel.get_arg_info(i, info.NAME),
                              kernel.get_arg_info(i, info.TYPE_NAME).strip(),
                              kernel.get_arg_info(i, info.ADDRESS_QUALIFIER)))
        self.arg_names = [a[0] for a in self.args]

    def _convert(self, name, type_name, qualifier, value):
        q = self.host.cl.kernel_arg_address_qualifier
        if qualifier in (q.GLOBAL, q.CONSTANT, q.LOCAL) or type_name.endswith("*"):
            return value
        if type_name == "real":
            return self.host.real(value)
        if type_name == "real4":
            if isinstance(value, tuple) and len(value) == 2:
                return self.host.vec(*value)
            return self.host.vec(value)
        try:
            return _SCALARS[type_name](value)
        except KeyError:
            raise TypeError(f"kernel {self.name}: argument {name} has a type ({type_name}) "
                            "the host cannot convert") from None

    def bind(self, args: dict) -> list:
        missing = [n for n in self.arg_names if n not in args]
        extra = sorted(set(args) - set(self.arg_names))
        if missing or extra:
            raise TypeError(f"kernel {self.name}: missing arguments {missing}, unknown {extra}")
        return [self._convert(n, t, q, args[n]) for n, t, q in self.args]

    def __call__(self, global_size: int, local_size: Optional[int], **args):
        bound = self.bind(args)
        local = (local_size,) if local_size else None
        return self.kernel(self.host.device.queue, (global_size,), local, *bound)


class KernelHost:
    """One precision and lane count on one device: host types, built kernels (cached by
    program, build options and name), argument packing and buffers."""

    def __init__(self, device, precision: str, lanes: Optional[int] = None):
        import pyopencl as cl
        self.cl = cl
        self.device = device
        if precision == "double" and not device.has_double:
            raise UserError(f"precision: 'double' is not supported by {device.label}")
        self.precision = precision
        self.real = np.float64 if precision == "double" else np.float32
        self.real4 = cl.cltypes.double4 if precision == "double" else cl.cltypes.float4
        self.lanes = lanes or device.lanes(precision)
        self._kernels = {}

    def kernel(self, program: str, defines: dict, name: str) -> NamedKernel:
        key = (program, tuple(sorted(defines.items())), name)
        k = self._kernels.get(key)
        if k is None:
            prg = self.device.build(program, defines)
            k = self._kernels[key] = NamedKernel(self, self.cl.Kernel(prg, name), name)
        return k

    def vec(self, v, w: float = 0.0):
        """A host value for a real4 argument: (x, y, z) of v and w."""
        out = np.zeros(1, self.real4)
        out[0]["x"], out[0]["y"], out[0]["z"] = v
        out[0]["w"] = w
        return out[0]

    def read_only(self, array: np.ndarray):
        cl = self.cl
        return cl.Buffer(self.device.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                         hostbuf=np.ascontiguousarray(array))

    def buffer(self, nbytes: int, write_only: bool = False):
        cl = self.cl
        flags = cl.mem_flags.WRITE_ONLY if write_only else cl.mem_flags.READ_WRITE
        return cl.Buffer(self.device.context, flags, size=max(int(nbytes), 4))

    def read(self, out: np.ndarray, buf, wait_for=None) -> np.ndarray:
        self.cl.enqueue_copy(self.device.queue, out, buf, wait_for=wait_for)
        return out

    def weight_args(self, table, u_scale=0.0, t_scale=0.0, u_last=0, t_last=0, c0=0.0,
                    inv_2eps2=0.0, sw_alpha=0.0) -> dict:
        """WEIGHT_PARAM_ARGS of weights.clh, the one weight argument list of every program:
        the fit's float32 table (or its buffer) and its shape (unused fields 0), the narrow term's
        constants, FPI-SW's α."""
        if not isinstance(table, self.cl.Buffer):
            table = self.read_only(np.asarray(table, dtype=np.float32))
        return {"weight_table": table,
                "weight_u_scale": u_scale, "weight_t_scale": t_scale, "weight_u_last": u_last,
                "weight_t_last": t_last, "weight_c0": c0, "weight_inv_2eps2": inv_2eps2,
                "weight_sw_alpha": sw_alpha}

    def work_group(self, kernel: NamedKernel, wanted: Optional[int]) -> int:
        return self.device.work_group_size(kernel.kernel, wanted)


class AdaptiveSize:
    """A launch size (a power of two between `low` and `high`) that doubles while launches
    take less than LAUNCH_SECONDS[0] and halves above LAUNCH_SECONDS[1]; fixed when
    adaptive is False."""

    def __init__(self, first: int, low: int, high: int, adaptive: bool = True):
        self.value, self.low, self.high, self.adaptive = max(low, first), low, high, adaptive

    def update(self, seconds: float) -> None:
        if not self.adaptive:
            return
        if seconds < LAUNCH_SECONDS[0] and self.value < self.high:
            self.value *= 2
        elif seconds > LAUNCH_SECONDS[1] and self.value > self.low:
            self.value //= 2


def first_launch_items(batch_paths: Optional[int], group: int) -> AdaptiveSize:
    """`batch_paths` (at most this many samples a launch) fixes the launch size; None adapts."""
    if batch_paths:
        return AdaptiveSize(pow2_at_most(max(1, batch_paths // CHUNK)), group, MAX_LAUNCH_ITEMS, False)
    return AdaptiveSize(FIRST_LAUNCH_ITEMS, group, MAX_LAUNCH_ITEMS)


@dataclass
class Reduction:
    records: np.ndarray     # (rows, WORDS)
    seconds: float
    kernel_seconds: float


def reduce_rows(host: KernelHost, kernel: NamedKernel, args: dict, *, rows: int, row_items: int,
                row_samples: int, group: int, size: AdaptiveSize, total_items: Optional[int] = None,
                first_arg: str = "first_item", first_row: int = 0,
                progress: Optional[Callable[[int], None]] = None) -> Reduction:
    """Run `kernel` over `rows` rows of `row_items` work-items (a power of two, >= group),
    item i of row r being flat item r * row_items + i, and return each row's record.

    The kernel takes the launch's first flat item as `first_arg`, writes one record per
    work-group to `group_records` and uses `scratch` (a record per work-item). Items past
    `total_items` (default: all rows) are not launched; a row cut short there is the
    canonical tree padded with empty records. `row_samples`: samples per row (progress).
    `first_row`: the rows are rows first_row.. of a larger space (a tile of pixels, one
    device's share): the kernel sees their flat items, and as rows are power-of-two blocks
    the launches keep the same alignment, so each row's record has the same bits.
    """
    cl = host.cl
    total = rows * row_items if total_items is None else total_items
    largest = max(group, min(MAX_LAUNCH_ITEMS, pow2_at_least(total), size.high))
    out = host.buffer(RECORD_BYTES * (largest // group), write_only=True)
    scratch = cl.LocalMemory(RECORD_BYTES * group)
    result = records.empty(rows)
    partial = records.PairwiseStream()

    def samples_before(item: int) -> int:
        row, rest = divmod(item, row_items)
        if row >= rows:
            return rows * row_samples
        return row * row_samples + min(row_samples, rest * CHUNK)

    start, kernel_ns, pos = time.perf_counter(), 0, 0
    while pos < total:
        align = pos & -pos if pos else MAX_LAUNCH_ITEMS
        n = max(group, min(size.value, align, pow2_at_least(total - pos), MAX_LAUNCH_ITEMS))
        t0 = time.perf_counter()
        evt = kernel(n, group, **args, **{first_arg: first_row * row_items + pos},
                     group_records=out, scratch=scratch)
        groups = np.empty((n // group, records.WORDS))
        host.read(groups, out, wait_for=[evt])
        kernel_ns += evt.profile.end - evt.profile.start
        if n >= row_items:
            first = pos // row_items
            whole = records.tree_reduce_rows(groups.reshape(n // row_items, row_items // group, records.WORDS))
            keep = min(whole.shape[0], rows - first)
            result[first:first + keep] = whole[:keep]
        else:
            partial.push(records.tree_reduce(groups), int(math.log2(n)))
            if (pos + n) % row_items == 0 or pos + n >= total:
                result[pos // row_items] = partial.total()
                partial = records.PairwiseStream()
        if progress:
            progress(samples_before(pos + n) - samples_before(pos))
        pos += n
        size.update(time.perf_counter() - t0)
    return Reduction(result, time.perf_counter() - start, kernel_ns * 1e-9)
