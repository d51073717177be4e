"""Synthetic visual-inertial sequences, the embedded default dataset (docs/synthetic.md).

- ``world``: the textured hallway (axis-aligned rectangles, procedural texture atlas), the rig's
  paths and camera mount;
- ``render``: the pinhole + radtan ray-casting renderer;
- ``sequence``: rig motion, simulated IMU array and rendered camera as a ``Sequence``, and the
  writer behind ``vimu synth``;
- ``semi``: real MagPIE IMU streams with images rendered along their aligned ground truth.
"""

#: The motion presets of ``sequence.SynthConfig`` (here, so that `vimu synth --help` lists them
#: without loading the renderer and the simulator).
PRESETS = ("hallway", "handheld", "realsense")
