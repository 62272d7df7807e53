"""The sync link's Python side: the ``sync:`` configuration (``ballu_rt.sync.config``) that the C++ daemon
``ballu-syncd`` reads as JSON, its pre-shared key (``ballu_rt.sync.keys``: ``ballu-rt sync keygen``), the
client end of a control session to the robot's agent (``ballu_rt.sync.link``: ``ControlLink``), and the
link's state on a bus (``ballu_rt.sync.status``)."""

#: The TCP port of the robot's agent (``ballu-rt agent``: its ``ballu-syncd`` carries ``--host`` commands);
#: a launch file's data link (its ``sync:`` section) uses its own, 7447 in the shipped files.
AGENT_PORT = 7448
