"""``hipsim sweep``: studies over grids of seeds, noise levels, friction laws and controllers,
run in-process or on Ray."""
