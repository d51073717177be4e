"""Virtual-IMU fusion, noise characterization and IMU simulation (pure numpy/scipy, no file I/O)."""

# Defaults the command line shows in its options, here so that `vimu fuse --help` and `vimu array
# --help` list them without loading numpy.
#: Relative singular-value tolerance of the lever-arm matrix Y (:mod:`vimu.fusion.array`).
DEFAULT_RANK_TOL = 0.05
#: Gap limit in nominal sample periods (:mod:`vimu.fusion.timealign`).
DEFAULT_MAX_GAP_PERIODS = 3.0
