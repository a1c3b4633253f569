"""dvsa bags: the type library, the data model, the readers and the recorder's writer.

- :mod:`.types`: our message definitions registered with rosbags' typestore (:class:`TypeLibrary`);
- :mod:`.model`: the run as arrays (:class:`Run`, one series per topic) and the full topic names;
- :mod:`.readers`: :func:`read_run`, with one reader per way of reading a bag behind one protocol;
- :mod:`.info`: :func:`bag_info`, what a bag holds as ``ros2 bag info`` says it (``dvsa bag info``);
- :mod:`.writer`: :class:`ThreadedBagWriter`, the recorder's crash-safe writer, on :class:`BagWriter`
  (rosbags' writer with one flushing storage per kind; MCAP chunks optionally zstd-compressed, :data:`COMPRESSIONS`).

Pure: no rclpy anywhere in the package.
"""
from .model import (ACTUATOR_STATE, CLOCK, CLUTCH_STATE, DECODED, DESIRED, DIAGNOSTICS, IDENTIFICATION,
                    JOINT_STATES, REFERENCE, TORQUE_COMMAND, ActuatorSeries, ClutchMessage, Collector, JointSeries,
                    Message, Run, topic)
from .info import BagInfo, TopicInfo, bag_info
from .readers import SALVAGE_READERS, StorageReader, locate, read_run
from .types import OWN_MESSAGES, TypeLibrary, find_interface_msgs, interface_msg_dirs, typestore_from_definitions
from .writer import COMPRESSIONS, STORAGES, BagWriter, ChunkCompression, FlushingStorage, ThreadedBagWriter, to_bag_qos

__all__ = [
    "ACTUATOR_STATE", "CLOCK", "CLUTCH_STATE", "DECODED", "DESIRED", "DIAGNOSTICS", "IDENTIFICATION", "JOINT_STATES",
    "REFERENCE", "TORQUE_COMMAND", "ActuatorSeries", "ClutchMessage", "Collector", "JointSeries", "Message", "Run",
    "topic", "BagInfo", "TopicInfo", "bag_info", "SALVAGE_READERS", "StorageReader", "locate", "read_run",
    "OWN_MESSAGES", "TypeLibrary", "find_interface_msgs", "interface_msg_dirs", "typestore_from_definitions",
    "COMPRESSIONS", "STORAGES", "BagWriter", "ChunkCompression", "FlushingStorage", "ThreadedBagWriter", "to_bag_qos",
]
