"""online-trav: online self-supervised traversability learning for off-road vehicles.

Sources, odometry, labeling, the model, offline and online learning, evaluation and
experiments, the live session, the viewer, the ROS 2 node and the ``online-trav`` command
(``cli``); docs/design.md maps the modules.
"""
