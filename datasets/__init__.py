"""Dataset readers and writers (MagPIE, ASL/EuRoC, TUM, DSO, ROS bags, Kalibr YAML, exports)."""

# The names `vimu export` offers, here so that `vimu export --help` lists them without loading
# the writers (numpy, scipy); vimu.datasets.export maps each to its writer.
#: Data containers of :func:`vimu.datasets.export.export`.
EXPORT_FORMATS = ("asl", "bag", "ros2", "dso")
#: Estimators :func:`vimu.datasets.export.export` writes a config folder for, in its order.
EXPORT_TARGETS = ("openvins", "vins-fusion", "kimera", "orbslam3", "basalt")
