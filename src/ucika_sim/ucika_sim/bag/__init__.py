"""Bags: rosbag2-compatible MCAP recordings, written and read without a rosbag2 install.

A bag is a folder ``<name>/`` holding ``metadata.yaml`` and one or more
``<name>_<i>.mcap`` files, exactly as ``ros2 bag record -s mcap`` (ROS 2
Jazzy, metadata version 9) lays it out, so ``ros2 bag info|play``, Foxglove,
rosbags and mcap + mcap_ros2 open it. The optimiser's run bags, the replay
and the recorder all write through :class:`BagWriter`.

    with BagWriter('runs/pso_0001', flush_period_s=1.0) as bag:
        bag.write('/optimiser/progress', progress_msg, time_ns)
        bag.write_raw('/pose', cdr_bytes, time_ns)     # bytes off the wire
    for topic, type_name, time_ns, msg in read_bag('runs/pso_0001'):
        ...
    bag_info('runs/pso_0001')           # `ros2 bag info`, checked against the files
    recover_bag('runs/pso_0001')        # after a SIGKILL / power loss

The parts, one job each (the rosbag2 source each follows is named there):

* :mod:`.layout` -- the constants of the layout;
* :mod:`.errors` -- :class:`BagError` and its kinds, each naming the file;
* :mod:`.definitions` -- type names, full message definitions (schema text)
  and ``RIHS01`` type hashes;
* :mod:`.cdr` -- exact CDR of generated message objects;
* :mod:`.qos` -- offered QoS profiles as stored in channel metadata;
* :mod:`.metadata_yaml`, :mod:`.metadata` -- metadata.yaml (PyYAML, in
  yaml-cpp's layout), checked on reading, files kept inside the folder;
* :mod:`.files` -- defensive MCAP file access (mmap, footer, summary CRC);
* :mod:`.writer`, :mod:`.reader`, :mod:`.info`, :mod:`.recovery`.

MCAP records are written and read by the ``mcap`` package, messages decoded
by ``mcap_ros2``; metadata is parsed and emitted by PyYAML.
"""

from .cdr import serialize_cdr
from .definitions import message_class, message_definition, message_type_name, type_description_hash
from .errors import BagCorruptError, BagError, BagTruncatedError, BagWriteError
from .info import bag_info, format_bag_info
from .qos import DEFAULT_QOS, QosProfile
from .reader import BagMessage, read_bag
from .recovery import RecoveryResult, drop_topics, recover_bag, salvageable_message_count
from .writer import BagWriter

__all__ = [
    'BagCorruptError',
    'BagError',
    'BagMessage',
    'BagTruncatedError',
    'BagWriteError',
    'BagWriter',
    'DEFAULT_QOS',
    'QosProfile',
    'RecoveryResult',
    'bag_info',
    'drop_topics',
    'format_bag_info',
    'message_class',
    'message_definition',
    'message_type_name',
    'read_bag',
    'recover_bag',
    'salvageable_message_count',
    'serialize_cdr',
    'type_description_hash',
]
