"""QoS profiles of the graph's topics, in one place so publishers, subscribers and the recorder agree."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# 1 kHz streams: reliable with deep history so neither controllers nor the recorder lose a sample.
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Commands: only the newest matters to the plant, but every one is taken (and counted) so a
# busy plant loses none; the queue bounds a flood (a second of 1 kHz commands).
COMMAND = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Latched state: a late subscriber gets the current plan at once.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Identification results: kept for late subscribers (one per experiment, 14 a run).
RESULTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# /diagnostics: 1 Hz status, as diagnostic_aggregator and rqt_robot_monitor expect it.
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Command topics (``reference``) taken as ros2_controllers' JointTrajectoryController takes them: the
# system default (reliable, volatile, depth 10) matches every publisher, latched or not. A second,
# TRANSIENT_LOCAL subscription beside it gets what a latched publisher sent before we matched.
COMMAND_TOPIC = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                           reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
