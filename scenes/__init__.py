"""The scenes bundled with gridnav, installed as the package data ``gridnav.scenes`` (see README.md)."""
