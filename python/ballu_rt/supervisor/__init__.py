"""The supervisor: creates a namespace's bus, runs the processes of a launch file, restarts them by policy.

``ballu-rt up CONFIG.yaml`` runs it in the foreground (under systemd on the robot, see ``deploy/``);
``ballu-rt status | stop | restart NAME | logs NAME`` talk to it over its control socket.
"""

from ballu_rt.supervisor.config import LaunchConfig, ProcessSpec, load_launch
from ballu_rt.supervisor.restart_policy import Policy, RestartPolicy

__all__ = ["LaunchConfig", "Policy", "ProcessSpec", "RestartPolicy", "load_launch"]
