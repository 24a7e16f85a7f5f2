"""Converters between gridnav's grid files and other groups' layouts:
:mod:`~gridnav.data.formats.zhu2017` (Zhu et al. 2017's scene dumps, both ways) and
:mod:`~gridnav.data.formats.kulhanek` (Kulhánek et al. 2021's compiled datasets, in)."""
