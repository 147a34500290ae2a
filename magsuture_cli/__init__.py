"""The ``msx`` command line: thin click adapters over :mod:`magsuture`."""
