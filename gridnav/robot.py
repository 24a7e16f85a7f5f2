"""The robot and camera a grid is made for, defined once for the scene planner
(:mod:`gridnav.sim.scene`), the renderer (:mod:`gridnav.sim.render_scene`) and the command line.
Imports nothing heavy, so the CLI can show these defaults in its help."""

#: Grid step α when neither the option nor the scene's ``gridnav_grid_step`` gives one.
DEFAULT_GRID_STEP_M = 0.5
#: A TurtleBot 2's base radius is about 0.18 m (the paper's robot is a TurtleBot).
DEFAULT_ROBOT_RADIUS_M = 0.18
#: Obstacles higher than this do not block (a TurtleBot with a camera mast).
DEFAULT_ROBOT_HEIGHT_M = 0.40
#: Camera height when neither the option nor the scene's ``gridnav_camera_height`` gives one.
DEFAULT_CAMERA_HEIGHT_M = 0.3
#: Vertical field of view of the camera, in degrees.
DEFAULT_FOVY_DEG = 60.0
#: Most states a scene's grid may have before planning starts (4 per cell of the floor, the
#: upper bound): the int16 distance matrix of 40,000 states takes 3.2 GB.
DEFAULT_MAX_STATES = 40_000
