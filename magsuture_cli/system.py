"""``msx system``: versions and compute device, for a bug report."""

from __future__ import annotations

import click


@click.command("system")
def command() -> None:
    """Print the versions of msx, Python and its libraries, and the compute device in use."""
    import platform

    import cv2
    import h5py
    import numpy

    from magsuture import __version__

    lines = [
        f"msx        {__version__}",
        f"python     {platform.python_version()} ({platform.platform()})",
        f"numpy      {numpy.__version__}",
        f"opencv     {cv2.__version__}",
        f"h5py       {h5py.__version__} (HDF5 {h5py.version.hdf5_version})",
    ]
    try:
        import torch

        device = "cuda: " + torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu"
        lines.append(f"torch      {torch.__version__}")
        lines.append(f"device     {device}")
        lines.append(f"threads    {torch.get_num_threads()} (torch intra-op), {__import__('os').cpu_count()} CPUs")
        cpu_caps = getattr(torch.backends.cpu, "get_cpu_capability", lambda: "unknown")()
        lines.append(f"cpu isa    {cpu_caps}")
        lines.append(f"cpu bf16   {_bf16_line()}")
    except ImportError:
        lines.append("torch      not installed")
    try:
        import onnxruntime

        lines.append(f"onnxrt     {onnxruntime.__version__} ({', '.join(onnxruntime.get_available_providers())})")
    except ImportError:
        lines.append("onnxrt     not installed")
    for line in lines:
        click.echo(line)


def _bf16_line() -> str:
    """Whether this CPU runs bf16 natively, which decides what ``msx train --amp`` does on it."""
    from magsuture.nn.cpu import native_bf16_flags

    flags = native_bf16_flags()
    if flags:
        return f"native ({', '.join(flags)}): train --amp uses bf16 autocast"
    return "not native (no amx_bf16 or avx512_bf16): train --amp trains in fp32"
