"""Run one rclpy node until Ctrl-C or SIGTERM and exit cleanly (status 0).

``rclpy.init()`` installs handlers that shut the default context down on
SIGINT and SIGTERM. A signal that arrives while the node is still being
constructed, or while ``rclpy.spin()`` is setting up its executor, then makes
rclpy raise an RCLError ("context is invalid") out of the constructor, and with
a plain ``rclpy.spin()`` the executor can miss the wake-up and block forever.
This runner treats any error raised after the context was shut down as part of
the shutdown, and spins with a finite wait so a missed wake-up costs at most
``poll_period_s``.
"""
import gc
import os
import signal
import sys
import threading
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

#: Exit code of a node that refused its start-up arguments (as argparse's).
EXIT_BAD_ARGUMENTS = 2


class NodeStartupError(Exception):
    """A node cannot start as asked (a parameter override it refuses); the message says why in one line."""

    def __init__(self, node_name: str, message: str):
        super().__init__(message)
        self.node_name = node_name


def run_node(make_node: Callable[[], Node], args: Optional[Sequence[str]] = None,
             poll_period_s: float = 0.25,
             main: Optional[Callable[[Node], int]] = None,
             make_executor: Callable[[], object] = SingleThreadedExecutor) -> int:
    """rclpy.init(args), build the node with make_node(), spin until shutdown.

    With ``main``, the executor spins in a background thread (serving the
    node's callbacks and service replies) while ``main(node)`` runs here; its
    return value is the exit code, and the node stops when it returns.
    Returns the exit code (0 for a stop by signal; a node that sets its
    ``exit_code`` attribute stops spinning with that code). A node that refuses its
    parameter overrides (:class:`NodeStartupError`, or rclpy's own
    ParameterException) logs one FATAL line instead of a traceback and the
    code is EXIT_BAD_ARGUMENTS. ``make_executor`` builds the executor (rclpy's
    single-threaded one unless a node needs another).
    """
    try:
        rclpy.init(args=args)
    except rclpy._rclpy_pybind11.RCLError as error:  # malformed --ros-args: rcl's own words, in one line
        name = os.path.basename((list(args) if args else sys.argv)[0] or "node")
        print(f"{name}: cannot start: {str(error).split(', at ')[0]}", file=sys.stderr)
        return EXIT_BAD_ARGUMENTS
    node = None
    executor = None
    spinner = None
    stop = threading.Event()
    code = 0
    try:
        node = make_node()
        # Start-up (rclpy, numpy, numba's compiled kernels) leaves a large heap;
        # a full garbage collection over it stalls the executor for tens of ms.
        # Freezing it keeps later collections to what the loop allocates.
        gc.collect()
        gc.freeze()
        executor = make_executor()
        executor.add_node(node)
        if main is not None:
            spinner = threading.Thread(target=_spin, args=(executor, poll_period_s, stop), daemon=True)
            spinner.start()
            code = main(node)
        else:
            _spin(executor, poll_period_s, stop, node)
            code = getattr(node, "exit_code", None) or code
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except NodeStartupError as error:
        rclpy.logging.get_logger(error.node_name).fatal(f"cannot start: {error}")
        code = EXIT_BAD_ARGUMENTS
    except ParameterException as error:
        if node is not None:
            raise
        rclpy.logging.get_logger(getattr(make_node, "__name__", "node")).fatal(f"cannot start: {error}")
        code = EXIT_BAD_ARGUMENTS
    except Exception:
        if rclpy.ok():
            raise
        # Otherwise a signal shut the context down mid-way: a clean stop.
    finally:
        # A second Ctrl-C (an impatient user, or `timeout -s INT`, which signals the command and its
        # process group) must not cut the clean-up short: a bag's footer, a file's last flush.
        held = _hold_signals()
        try:
            stop.set()
            if spinner is not None:
                spinner.join(timeout=2.0)
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            _restore_signals(held)
    return code


def _hold_signals() -> dict:
    """Ignore SIGINT and SIGTERM (main thread only); returns what to restore."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {signum: signal.signal(signum, signal.SIG_IGN) for signum in (signal.SIGINT, signal.SIGTERM)}


def _restore_signals(held: dict) -> None:
    for signum, handler in held.items():
        signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


def quiet_at_shutdown(node: Node, callback: Callable) -> Callable:
    """``callback``, except that an error it raises once ``node``'s context is shut down ends it
    silently: a publish racing Ctrl-C fails with "context is invalid", and the events executor
    logs a callback's error as a FATAL traceback where the node is only stopping."""

    def guarded(*args):
        try:
            return callback(*args)
        except Exception:
            if node.context.ok():
                raise
            return None

    return guarded


def events_executor(context=None):
    """rclpy's C++ events executor where this rclpy has it (a fraction of the Python executor's cost
    per callback), else the single-threaded one; on ``context`` (default: rclpy's)."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def _spin(executor, poll_period_s, stop, node=None):
    while rclpy.ok() and not stop.is_set() and getattr(node, "exit_code", None) is None:
        executor.spin_once(timeout_sec=poll_period_s)
