"""OpenCL: device choice, program builds, the kernel host and its launch loop; the kernels
themselves (fpi_cl/device/kernels, shipped as package data)."""
from fpi_cl.device.opencl import Device, all_devices, device_label, open_device, select_device

__all__ = ["Device", "all_devices", "device_label", "open_device", "select_device"]
