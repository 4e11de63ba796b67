"""OpenCL device choice and program builds (built once per option set, then cached)."""
from __future__ import annotations

import os
from pathlib import Path

from fpi_cl.errors import NoDeviceError, UserError

KERNEL_DIR = Path(os.environ.get("FPI_CL_KERNELS", Path(__file__).resolve().parent / "kernels"))


def _cl():
    import pyopencl as cl
    return cl


def all_devices() -> list:
    """[(platform, device)] in the order `fpi-cl devices` numbers them."""
    cl = _cl()
    try:
        platforms = cl.get_platforms()
    except cl.Error:
        return []
    out = []
    for p in platforms:
        try:
            out.extend((p, d) for d in p.get_devices())
        except cl.Error:
            continue
    return out


def _from_env(spec: str, devices):
    # PYOPENCL_CTX is "platform[:device]" (indices or name substrings), as pyopencl reads it.
    parts = spec.split(":")
    platforms = []
    for p, _ in devices:
        if p not in platforms:
            platforms.append(p)
    def pick(items, key, names):
        if key.isdigit():
            i = int(key)
            return items[i] if i < len(items) else None
        hits = [x for x, n in zip(items, names) if key.lower() in n.lower()]
        return hits[0] if hits else None
    plat = pick(platforms, parts[0], [p.name for p in platforms]) if parts[0] else platforms[0]
    if plat is None:
        return None
    devs = [d for p, d in devices if p == plat]
    if len(parts) < 2 or not parts[1]:
        return devs[0] if devs else None
    return pick(devs, parts[1], [d.name for d in devs])


def select_device(spec=None):
    """--device (index from `fpi-cl devices` or name substring), else PYOPENCL_CTX,
    else the first GPU, else the first CPU."""
    cl = _cl()
    devices = all_devices()
    if not devices:
        raise NoDeviceError("no OpenCL device found (is an ICD such as pocl-opencl-icd installed?)")
    if spec is not None:
        spec = str(spec)
        if spec.isdigit():
            i = int(spec)
            if i >= len(devices):
                raise UserError(f"--device: no device {i} (there are {len(devices)}; see `fpi-cl devices`)")
            return devices[i][1]
        hits = [d for p, d in devices if spec.lower() in d.name.lower() or spec.lower() in p.name.lower()]
        if not hits:
            raise UserError(f"--device: no device name contains '{spec}' (see `fpi-cl devices`)")
        return hits[0]
    env = os.environ.get("PYOPENCL_CTX")
    if env:
        dev = _from_env(env, devices)
        if dev is None:
            raise UserError(f"PYOPENCL_CTX: '{env}' matches no OpenCL device (see `fpi-cl devices`)")
        return dev
    for kind in (cl.device_type.GPU, cl.device_type.CPU):
        for _, d in devices:
            if d.type & kind:
                return d
    return devices[0][1]


def is_device_list(spec) -> bool:
    """A --device that names several devices: `all` or a comma-separated list."""
    return spec is not None and (str(spec).strip().lower() == "all" or "," in str(spec))


def select_devices(spec=None) -> list:
    """The devices of a --device: `all` (every device of the kind chosen without
    --device: the same name and platform), a list `0,2` (each item an index or a name
    substring; an index may repeat, which opens it twice: two contexts and queues on one
    device), or one device. A list may not mix kinds of device, as results are
    bit-identical only on one kind."""
    if not is_device_list(spec):
        return [select_device(spec)]
    text = str(spec).strip()
    if text.lower() == "all":
        first = select_device(None)
        chosen = [d for _, d in all_devices() if _kind(d) == _kind(first)]
    else:
        parts = [p.strip() for p in text.split(",")]
        if not all(parts):
            raise UserError(f"--device: '{text}' has an empty item (give e.g. 0,1 or all)")
        chosen = [select_device(p) for p in parts]
    kinds = sorted({device_label(d) for d in chosen})
    if len(kinds) > 1:
        raise UserError(f"--device: '{text}' mixes kinds of device ({'; '.join(kinds)}): results "
                        "are bit-identical only on one kind, so list devices of one kind")
    return chosen


def _kind(device) -> tuple:
    return (device.name.strip(), device.platform.name.strip())


def device_label(device) -> str:
    return f"{device.name.strip()} ({device.platform.name.strip()})"


class Device:
    """A context and profiling queue on one device, with a cache of built programs."""

    def __init__(self, device):
        cl = _cl()
        self.device = device
        self.context = cl.Context([device])
        self.queue = cl.CommandQueue(self.context, properties=cl.command_queue_properties.PROFILING_ENABLE)
        self._programs = {}

    @property
    def label(self) -> str:
        return device_label(self.device)

    @property
    def has_double(self) -> bool:
        return bool(self.device.double_fp_config)

    def lanes(self, precision: str) -> int:
        """Paths per work-item in vector lanes: a 512-bit register's worth on CPUs (PoCL
        turns OpenCL vectors into SIMD), 1 on GPUs (SIMT already spreads work-items)."""
        cl = _cl()
        if self.device.type & cl.device_type.GPU:
            return 1
        return 8 if precision == "double" else 16

    def build(self, program: str, defines: dict):
        key = (program, tuple(sorted(defines.items())))
        prg = self._programs.get(key)
        if prg is None:
            cl = _cl()
            source = (KERNEL_DIR / program).read_text()
            # Single-precision denormals are flushed: x86 CPUs run them in microcode (the
            # solver ran at half speed from exp() underflowing), and values below 1e-38 carry
            # nothing here, where weights live in log space.
            # Argument info lets the host bind kernel arguments by name (device/host.py).
            options = ([f"-I{KERNEL_DIR}", "-cl-denorms-are-zero", "-cl-kernel-arg-info"]
                       + os.environ.get("FPI_CL_BUILD_FLAGS", "").split()
                       + [f"-D{k}={v}" for k, v in sorted(defines.items())])
            prg = cl.Program(self.context, source).build(options=options)
            self._programs[key] = prg
        return prg

    def work_group_size(self, kernel, wanted: int | None) -> int:
        """The wanted size (a power of two), or the largest power of two <= 64 the kernel allows."""
        cl = _cl()
        limit = min(kernel.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE, self.device),
                    self.device.max_work_group_size)
        size = wanted or 64
        while size > limit:
            size //= 2
        return max(size, 1)


def open_device(spec=None) -> Device:
    if is_device_list(spec):
        raise UserError(f"--device: '{spec}' names several devices and this runs on one "
                        "(solve, render and validate split over several: docs/cluster.md)")
    return Device(select_device(spec))


def open_devices(spec=None) -> list[Device]:
    """A context and queue for each device of a --device (select_devices)."""
    return [Device(d) for d in select_devices(spec)]
