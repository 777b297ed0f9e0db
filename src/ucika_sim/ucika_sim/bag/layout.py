"""Facts of the rosbag2 Jazzy MCAP layout every part of the bag code shares."""

MCAP_PROFILE = 'ros2'
MESSAGE_ENCODING = 'cdr'
STORAGE_IDENTIFIER = 'mcap'
METADATA_VERSION = 9
METADATA_FILENAME = 'metadata.yaml'
ROSBAG2_METADATA_NAME = 'rosbag2'
MCAP_MAGIC = b'\x89MCAP0\r\n'
# rosbag2's starting_time of a bag without messages: nanoseconds::max().
NO_START_NS = 2**63 - 1
# libmcap's default chunk size, which rosbag2_storage_mcap keeps.
DEFAULT_CHUNK_SIZE = 768 * 1024
LIBRARY = 'ucika_sim.bag'
