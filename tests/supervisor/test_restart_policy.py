"""Restart decisions: policy, exponential backoff, start limit in a sliding window."""

from __future__ import annotations

from ballu_rt.supervisor.restart_policy import Policy, RestartPolicy, RestartTracker


def test_policies() -> None:
    assert RestartPolicy(Policy.ALWAYS).wants_restart(0)
    assert RestartPolicy(Policy.ON_FAILURE).wants_restart(1)
    assert RestartPolicy(Policy.ON_FAILURE).wants_restart(-9)  # killed by a signal
    assert not RestartPolicy(Policy.ON_FAILURE).wants_restart(0)
    assert not RestartPolicy(Policy.NEVER).wants_restart(1)


def test_backoff_doubles_up_to_the_maximum() -> None:
    t = RestartTracker(RestartPolicy(backoff_s=0.1, backoff_max_s=0.5, max_restarts=10, window_s=100))
    delays = [t.on_exit(1, now_s=i, ran_for_s=0.1) for i in range(5)]
    assert delays == [0.1, 0.2, 0.4, 0.5, 0.5]


def test_a_healthy_run_resets_the_backoff() -> None:
    t = RestartTracker(RestartPolicy(backoff_s=0.1, max_restarts=10, window_s=100, reset_after_s=5))
    assert t.on_exit(1, 0.0, 0.1) == 0.1
    assert t.on_exit(1, 1.0, 0.1) == 0.2
    assert t.on_exit(1, 20.0, 10.0) == 0.1


def test_start_limit_marks_failed_and_the_window_slides() -> None:
    t = RestartTracker(RestartPolicy(backoff_s=0.0, max_restarts=3, window_s=10))
    assert [t.on_exit(1, float(i), 0.1) for i in range(3)] == [0.0, 0.0, 0.0]
    assert t.on_exit(1, 3.0, 0.1) is None and t.limit_hit
    assert t.recent(3.0) == 3
    # 15 s later the old restarts have left the window
    assert t.on_exit(1, 15.0, 0.1) == 0.0 and not t.limit_hit


def test_clean_exit_under_on_failure_is_final_not_failed() -> None:
    t = RestartTracker(RestartPolicy(Policy.ON_FAILURE))
    assert t.on_exit(0, 0.0, 1.0) is None and not t.limit_hit
