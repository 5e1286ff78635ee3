"""``sioc bag record`` and ``sioc bag play``: rosbag2 over live ROS 2 topics, as ``ros2 bag``.

- ``sioc bag record OUT --topics T... [--duration S] [--storage mcap|sqlite3]`` follows
  Jazzy's ``ros2 bag record``: a requested topic is subscribed once a *publisher* of it
  exists (a topic seen only through subscribers waits), *serialized* (``raw=True``: the
  wire bytes are stored unchanged), with the QoS the publishers offer (reliable only if
  every publisher is, transient-local only if every publisher is, so latched messages
  are received). The publishers' offered profiles and type hash go into the metadata
  (``offered_qos_profiles``). A publisher that appears later and cannot be served by
  the current request (best effort, or volatile, under a reliable / transient-local
  request) makes the recorder subscribe again with a request that serves every
  publisher (``ros2 bag record`` only warns and loses its messages). Receive stamps:
  the middleware's receive time; with ``use_sim_time:=true`` the node clock, and topics
  are subscribed only once ``/clock`` has started (as rosbag2). Stops on SIGINT/SIGTERM
  or after ``--duration`` seconds and closes the bag.
- ``sioc bag play BAG [-r R] [--clock [HZ]] [--loop]`` publishes the stored bytes
  unchanged with their original timing scaled by ``R``, with the recorded QoS, and
  ``/clock`` (bag time, :class:`sioc_ros.pipeline.bag.PlayClock`: monotonic, never past
  the next message, within the bag's span) when asked, so a node with
  ``use_sim_time:=true`` runs as if live.

Both take ``--ros-args ...`` last (remaps, ``-p use_sim_time:=true``) and use the ROS
environment as given (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``: source
``scripts/rosenv.sh`` for the project's loopback-only rule). SIGINT and SIGTERM are
caught by the command itself (rclpy's handlers are not installed, so the ROS context
stays valid until the command shuts it down): waiting, playing and recording end at
once, a bag being written is closed and readable, no traceback. Exit 0 on success and
after SIGINT/SIGTERM, 2 on bad input with a one-line ``sioc: error: ...``, and
:data:`WRITE_FAILED` (3) when ``record`` stopped because the bag could not be written (a
full disk): what was written is kept, readable (the message says if ``sioc bag reindex``
is needed). The bag is written as it comes (:mod:`sioc_ros.pipeline.recording`): a
recorder killed with SIGKILL loses at most its last 100 messages or 1 s, and ``sioc bag
reindex`` makes what it wrote readable.

One role a module: :mod:`.record` (the recorder), :mod:`.play` (the player),
:mod:`.player_clock` (its ``/clock``), :mod:`.qos` (profiles to and from rosbags', the
recorder's request), :mod:`.session` (ROS start and end, message classes); the player's
services and the recorder's topic selection are :mod:`sioc_ros.nodes.bag_control`.
"""

from sioc_ros.nodes.bag_tools.play import ACK_TIMEOUT, WAIT_TIMEOUT, play
from sioc_ros.nodes.bag_tools.qos import (
    PLAY_DEPTH,
    RECORD_DEPTH,
    qos_from_rosbags,
    qos_to_rosbags,
    subscription_qos,
)
from sioc_ros.nodes.bag_tools.record import WRITE_FAILED, record
from sioc_ros.nodes.bag_tools.session import message_class
from sioc_ros.nodes.signals import Stop

__all__ = ['ACK_TIMEOUT', 'PLAY_DEPTH', 'RECORD_DEPTH', 'WAIT_TIMEOUT', 'WRITE_FAILED', 'Stop',
           'message_class', 'play', 'qos_from_rosbags', 'qos_to_rosbags', 'record',
           'subscription_qos']
