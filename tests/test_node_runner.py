"""The node runner's shutdown helpers, without a process."""

import pytest
import rclpy

from ucika_sim.ros.node_runner import quiet_at_shutdown


def test_a_callback_error_is_raised_while_running_and_silent_once_the_context_is_shut_down():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("quiet_at_shutdown_probe", context=context)
    calls = []

    def publish_like(value):
        calls.append(value)
        raise RuntimeError("publisher's context is invalid")

    guarded = quiet_at_shutdown(node, publish_like)
    try:
        with pytest.raises(RuntimeError, match="context is invalid"):
            guarded(1)
    finally:
        rclpy.shutdown(context=context)
    assert guarded(2) is None
    assert calls == [1, 2]
    node.destroy_node()
