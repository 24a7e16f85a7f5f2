"""Everything that needs MuJoCo (the ``[render]`` extra): scenes as grids and their rendering.

- :mod:`~gridnav.sim.scene`: where a round robot can stand in an MJCF scene, which moves are clear;
- :mod:`~gridnav.sim.render`: headless views at grid poses (EGL or OSMesa, chosen once);
- :mod:`~gridnav.sim.config`: ``RenderConfig``, the typed options of ``gridnav render-scene``;
- :mod:`~gridnav.sim.render_scene`: ``gridnav render-scene``, scene → grid file (or shard part files);
- :mod:`~gridnav.sim.bundled`: the bundled scenes rendered at their defaults (``gridnav data``);
- :mod:`~gridnav.sim.motion`: a robot's actions with actuation error at continuous poses (``gridnav drive``).

The scenes themselves ship as package data in ``gridnav.scenes`` (the top-level ``scenes/``).
"""
