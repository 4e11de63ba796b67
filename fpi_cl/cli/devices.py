"""`fpi-cl devices`: the OpenCL devices, numbered for --device."""
from __future__ import annotations

import click

from fpi_cl.errors import UserError


def _device_type(cl, dev) -> str:
    for flag, name in ((cl.device_type.GPU, "GPU"), (cl.device_type.CPU, "CPU"),
                       (cl.device_type.ACCELERATOR, "accelerator")):
        if dev.type & flag:
            return name
    return cl.device_type.to_string(dev.type)


@click.command()
def devices():
    """List OpenCL platforms and devices, numbered for --device."""
    import pyopencl as cl

    from fpi_cl.device import opencl as devmod
    found = devmod.all_devices()
    if not found:
        raise UserError("no OpenCL device found (is an ICD such as pocl-opencl-icd installed?)")
    try:
        default = devmod.select_device(None)
    except UserError:
        default = None      # a bad PYOPENCL_CTX only matters to runs without --device
    rows = []
    for i, (plat, dev) in enumerate(found):
        rows.append((str(i) + ("*" if dev == default else ""), dev.name.strip(), plat.name.strip(),
                     _device_type(cl, dev), str(dev.max_compute_units),
                     f"{dev.global_mem_size / 2 ** 30:.1f} GiB",
                     "yes" if dev.double_fp_config else "no"))
    heads = ("#", "device", "platform", "type", "units", "memory", "double")
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(heads)]
    click.echo("  ".join(h.ljust(w) for h, w in zip(heads, widths)).rstrip())
    for r in rows:
        click.echo("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    if default is not None:
        click.echo("* used without --device (PYOPENCL_CTX, else the first GPU, else the first CPU)")


COMMANDS = [devices]
