"""The sync link's Python side: the ``sync:`` configuration (``ballu_rt.sync.config``) that the C++ daemon
``ballu-syncd`` reads as JSON, its pre-shared key (``ballu_rt.sync.keys``: ``ballu-rt sync keygen``), and the
client end of a control session to the robot's agent (``ballu_rt.sync.link``: ``ControlLink``)."""
