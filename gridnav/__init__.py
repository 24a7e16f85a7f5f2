"""gridnav: offline grid environments for multi-environment visual navigation.

Every part of gridnav meets at one file format, the HDF5 grid environment of schema v1
(documented in ``data/README.md``):

- :mod:`gridnav.grid` builds the state graph and all-pairs shortest paths from a free-cell mask;
- :mod:`gridnav.dataset` writes grid files atomically and reads them lazily or into memory;
- :mod:`gridnav.validate` checks a file against the schema and returns a list of problems;
- :mod:`gridnav.zhu2017` converts to and from Zhu et al. 2017's scene dumps.
"""

__version__ = "0.1.0"
