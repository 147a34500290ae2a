"""File formats: one module per file kind, each with its schema, version, writer and reader.

See ``docs/formats.md`` for the prose specification. Every file records its kind
and format version (HDF5 root attributes / YAML top keys ``msx_format`` and
``msx_version``), the msx version and the command line that made it.
"""
