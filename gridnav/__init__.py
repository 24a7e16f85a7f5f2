"""gridnav: offline grid environments for multi-environment visual navigation.

Every part of gridnav meets at one file format, the HDF5 grid environment of schema v1
(documented in ``data/README.md``). The subpackages follow the install's extras:

- :mod:`gridnav.data`: the file format and the data toolkit (the base install): reader and
  writer, validation, checksums, dataset cards, info, preview, HTTP reads, converters;
- :mod:`gridnav.env`: the environments an agent steps (gymnasium, and vectorised in torch);
- :mod:`gridnav.sim`: MuJoCo scenes as grids and their rendering (``[render]``);
- :mod:`gridnav.real`: real robot photos into grid files (``[real]``);
- at the top: :mod:`gridnav.cli` (the ``gridnav`` command), :mod:`gridnav.errors`,
  :mod:`gridnav.outputs` (how every command writes files) and :mod:`gridnav.robot` (the
  robot a grid is made for). :mod:`gridnav.moved` keeps the import paths of modules that
  moved working.
"""

from gridnav import moved

__version__ = "0.1.0"

moved.install()
