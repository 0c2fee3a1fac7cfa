"""A live ROS 2 node without ROS: rmw_zenoh's wire format spoken with ``eclipse-zenoh``.

``wire`` (key expressions, liveliness tokens, attachment), ``interfaces`` (message types,
type hashes, CDR), ``participant`` (a Zenoh session as a ROS node), ``pairing`` (image and
scan by stamp), ``messages`` (what the node publishes), ``node`` (the traversability node),
``command`` (``online-trav ros2``), ``playback`` (frames as a vehicle's drivers publish them,
for the tests and ``tools/bench_ros2.py``). Only ``participant`` imports Zenoh.
"""
