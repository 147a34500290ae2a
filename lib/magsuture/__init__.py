"""msx: localization and control of a magnetic suture needle.

The core library, importable without click; only :mod:`magsuture.nn` imports torch.
"""

from __future__ import annotations

__version__ = "0.1.0"
__all__ = ["__version__"]
