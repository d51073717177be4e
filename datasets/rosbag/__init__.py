"""ROS1 ``.bag`` and ROS2 (``.db3``, ``.mcap``, or a bag folder) recordings ↔ ``Sequence``, via rosbags.

Reading maps topics to streams with a ``TopicMap``. The defaults cover the MagPIE rig:

- camera ``cam0``: ``/camera/color/image_raw`` (+ ``/camera/color/camera_info``), RealSense D435i;
  ``<image topic>/compressed`` is used when the raw topic is absent;
- IMUs: ``imu0`` = ``/camera/imu`` (RealSense, Kalibr's body), ``imu1``..``imu5`` =
  ``/imu_chatter_B1``..``B5`` (Kalibr's ``imuK`` names, so a Kalibr chain's entries match);
- ground truth: ``/ground_truth`` (any stamped pose), or Tango's
  ``/tango/transform/start_of_service_T_device`` and
  ``/tango/transform/area_description_T_start_of_service``, composed as in ``vimu.datasets.tango``;
- ``/tf_static``: fixed transforms from the body frame to camera and IMU frames.

Message types: ``sensor_msgs/Image`` (mono8, mono16, rgb8, bgr8, rgba8, bgra8; colour returned
as RGB), ``sensor_msgs/CompressedImage`` (anything OpenCV decodes), ``sensor_msgs/Imu``,
``sensor_msgs/CameraInfo`` (plumb_bob/radtan, equidistant), ground truth as
``geometry_msgs/PoseStamped``, ``TransformStamped`` or ``nav_msgs/Odometry``. Stamps come from
``header.stamp`` (int ns exact); images are fetched lazily from the bag.

Writing (``write_bag``) produces the same topics for ROS1 (Noetic types) or ROS2 (Humble types;
sqlite3 or mcap storage), so a written sequence reads back identical.

Layout (as rosbags' own): :mod:`~vimu.datasets.rosbag.topics` (topic maps, message types),
:mod:`~vimu.datasets.rosbag.messages` (message ↔ array conversion), :mod:`~vimu.datasets.rosbag.read`
(bag → ``Sequence``), :mod:`~vimu.datasets.rosbag.write` (``Sequence`` → bag).
"""

from vimu.datasets.rosbag.messages import decode_image
from vimu.datasets.rosbag.read import BagImageLoader, read_bag
from vimu.datasets.rosbag.topics import DEFAULT_TOPICS, CameraTopics, TopicMap
from vimu.datasets.rosbag.write import write_bag

__all__ = [
    "DEFAULT_TOPICS",
    "BagImageLoader",
    "CameraTopics",
    "TopicMap",
    "decode_image",
    "read_bag",
    "write_bag",
]
