"""The data toolkit: gridnav's file format and everything that reads or writes it without a
simulator (the base install).

- :mod:`~gridnav.data.schema`: the constants of HDF5 grid schema v1 (``data/README.md``);
- :mod:`~gridnav.data.layout`: the file's layout, one description that the writer, the reader,
  the part files and the converters share;
- :mod:`~gridnav.data.grid`: states, the move graph and all-pairs shortest paths from a free-cell mask;
- :mod:`~gridnav.data.dataset`: ``GridWriter`` (atomic) and ``GridFile`` (lazy or in memory);
- :mod:`~gridnav.data.parts`: render shards' part files and ``gridnav merge``;
- :mod:`~gridnav.data.validate`: ``gridnav validate``, the schema check; :mod:`~gridnav.data.checksums`
  its ``--verify`` stage; :mod:`~gridnav.data.hdf5` the HDF5 error helpers under both;
- :mod:`~gridnav.data.card`: the dataset card model; :mod:`~gridnav.data.annotate`: ``gridnav
  annotate`` and ``gridnav card``, which write one;
- :mod:`~gridnav.data.summary` (``gridnav info``), :mod:`~gridnav.data.preview` (``gridnav preview``
  and the maps' visual language);
- :mod:`~gridnav.data.transport` (HTTP range reads), :mod:`~gridnav.data.cache` (the verified
  download cache), :mod:`~gridnav.data.remote` (both, as one public module);
- :mod:`gridnav.data.formats`: converters from and to other groups' layouts.
"""
