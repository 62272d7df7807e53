"""The sync link's Python side: the ``sync:`` configuration (``ballu_rt.sync.config``) that the C++ daemon
``ballu-syncd`` reads as JSON, and its pre-shared key (``ballu_rt.sync.keys``: ``ballu-rt sync keygen``)."""
