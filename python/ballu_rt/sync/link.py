"""The client end of a control session through ``ballu-syncd`` (the C++ ``ballu_rt._core.sync.ControlLink``).

A control session is a byte tunnel from the workstation to the robot's agent (a Unix stream socket the robot's
daemon was started with, ``ballu-syncd --listen H:P --control-socket PATH``), authenticated and encrypted by
the sync link's handshake and key (``ballu_rt.sync.keys``)::

    from ballu_rt.sync.link import ControlLink, LinkError

    with ControlLink("robot.local", 7447, key_file) as link:
        link.send(b'{"cmd": "status"}\\n')
        reply = link.recv(timeout_s=2.0)      # bytes as they came: reassemble lines yourself

``ControlLink(host, port, key_file, timeout_s=5.0)`` connects (TCP_NODELAY) and handshakes within
``timeout_s``. ``send(data: bytes)`` sends; ``recv(timeout_s) -> bytes`` returns what arrived (at least one
byte), ``b""`` once the agent closed its end (every later call too), and raises ``TimeoutError`` when nothing
came within ``timeout_s``; ``close()`` ends the session (also on leaving a ``with`` block). Blocking calls
release the GIL and let Ctrl-C through.

Every failure is a ``LinkError`` (a ``RuntimeError``) with the reason, e.g.
``cannot connect to robot.local:7447: connection refused``, ``handshake timed out (robot.local:7447)``,
``handshake failed: authentication failed (wrong key, or not a ballu-rt peer) (...)``,
``handshake failed: this daemon does not offer control (no --control-socket) (...)``,
``the robot's agent is not running (/run/ballu-rt/agent.sock: connection refused)``,
``the daemon closed the connection (...)`` (it died, or the link broke), or the key file's refusal.
The bytes themselves are the agent's protocol; nothing here interprets them.
"""

from __future__ import annotations

from ballu_rt._core.sync import ControlLink, LinkError

__all__ = ["ControlLink", "LinkError"]
