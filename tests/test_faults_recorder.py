"""Hostile input given to ``ucika-record`` and the recorder's machinery: each ends clearly, nothing recorded is lost.

Arguments it cannot use are one line and exit 2 (what argparse or the node
says, never a traceback); a full disk stops the recording in one line that
says how many messages are on disk, and ``ucika-bag recover`` keeps exactly
those; a topic that gains a second type names the publishers it does not
record; on simulated time, what comes before the first ``/clock`` is logged
at it, not in 1970. The module ends with one summary line.
"""

import shutil
import subprocess
import time

import pytest

from fault_helpers import count_case, mounted_tmpfs, new_tally, summary_fixture
from ros_helpers import installed_executable, process_log, spin_until, wait_until

TIMEOUT_S = 60

_tally = new_tally(silently_wrong=True)

fault_summary = summary_fixture('recorder', _tally)


def judge(clear: bool, crashed: bool = False, hung: bool = False, wrong: bool = False, lost: bool = False):
    count_case(_tally, clear, crashed, hung, wrong, lost)


def record(*args):
    return subprocess.run([str(installed_executable('ucika_sim', 'ucika-record')), *args],
                          capture_output=True, text=True, timeout=TIMEOUT_S, check=False)


@pytest.mark.parametrize('args, expect', [
    (['-o', '/'], 'is not a usable bag folder name'),  # before: a ValueError traceback
    (['-o', '{taken}'], 'exists and is not empty'),
    (['--flush-period', '-1'], 'flush_period_s = -1.0 is invalid'),
    (['--flush-period', 'nan'], 'flush_period_s = nan is invalid'),
    (['-e', '(['], 'unterminated character set'),
    (['bad topic!'], 'topic name must not contain'),
    (['--bogus'], 'unrecognised arguments: --bogus'),
    (['--ros-args', '-p'], "Couldn't parse trailing -p flag"),  # before: an RCLError traceback
    (['--ros-args', '-p', 'queue_depth:=0'], 'queue_depth = 0 is invalid'),
], ids=['root', 'taken', 'negative_flush', 'nan_flush', 'bad_regex', 'bad_topic', 'unknown_option',
        'dangling_ros_flag', 'ros_parameter_out_of_range'])
def test_arguments_it_cannot_use_are_one_line_and_exit_2(tmp_path, args, expect):
    taken = tmp_path / 'taken'
    taken.mkdir()
    (taken / 'notes.txt').write_text('x')
    args = [arg.format(taken=taken) for arg in args]
    if '-o' not in args:
        args = ['-o', str(tmp_path / 'bag'), *args]
    try:
        done = record(*args)
    except subprocess.TimeoutExpired:
        judge(False, hung=True)
        raise
    # rcl logs its own "[ERROR] [rcl]: Failed to parse ..." before ours: one line of the tool's own
    lines = [line for line in done.stderr.splitlines() if line.strip() and '[rcl]' not in line
             and not line.startswith(('usage:', ' '))]
    crashed = 'Traceback' in done.stderr
    clear = done.returncode == 2 and len(lines) == 1 and expect in lines[0]
    judge(clear, crashed=crashed, wrong=done.returncode == 0)
    assert not crashed, done.stderr
    assert clear, (done.returncode, done.stderr)
    assert (taken / 'notes.txt').read_text() == 'x' and not (tmp_path / 'bag' / 'metadata.yaml').exists()


def test_ros_arguments_after_ros_args_reach_the_node_not_the_topic_list(probe_node, ros_processes, tmp_path):
    # Before: argparse took `x:=y` of `--ros-args -p x:=y` for a topic to record, and rcl got a bare -p.
    bag = tmp_path / 'bag'
    recorder = ros_processes.run('ucika_sim', 'ucika-record', '-o', str(bag), '/rosout', '--ros-args',
                                 '-p', 'flush_period_s:=0.25', '-r', '__node:=named_recorder')
    found = wait_until(lambda: 'recording /rosout into' in process_log(recorder), 30)
    log = process_log(recorder)
    right = found and 'x:=y' not in log and '[named_recorder]' in log
    if recorder.poll() is None:
        ros_processes.assert_clean_stop(recorder)
    judge(right, crashed='Traceback' in process_log(recorder), wrong=not right)
    assert right, process_log(recorder)


@pytest.fixture
def probe_node(make_node):
    return make_node()


def test_a_full_disk_is_one_line_naming_what_is_on_disk_and_recover_keeps_exactly_that(make_node, ros_executor, ros_processes, tmp_path):
    # Before: "recorded 2427 messages" when 1,109 were on disk, after a traceback from the callback.
    from std_msgs.msg import String
    from ucika_sim.bag import bag_info, recover_bag

    with mounted_tmpfs(tmp_path / 'disk', '160k') as disk:
        talker = make_node()
        ros_executor.add_node(talker)
        chatter = talker.create_publisher(String, '/fault_chatter', 100)
        recorder = ros_processes.run('ucika_sim', 'ucika-record', '-o', str(disk / 'bag'), '/fault_chatter',
                                     '--flush-period', '0.05')
        assert spin_until(ros_executor, lambda: chatter.get_subscription_count() > 0, 60), process_log(recorder)
        deadline = time.monotonic() + TIMEOUT_S
        sent = 0
        while recorder.poll() is None and time.monotonic() < deadline:
            chatter.publish(String(data='x' * 400 + str(sent)))
            sent += 1
            ros_executor.spin_once(timeout_sec=0.001)
        hung = recorder.poll() is None
        if hung:
            ros_processes.stop(recorder)
        log = process_log(recorder)
        shutil.copytree(disk / 'bag', tmp_path / 'copy')
    lines = [line for line in log.splitlines() if 'disk fault' in line]
    crashed = 'Traceback' in log or recorder.returncode not in (1,)
    clear = len(lines) == 1 and 'No space left on device' in lines[0] and 'ucika-bag recover' in lines[0]
    claimed = int(lines[0].split(' of the ')[0].rsplit(' ', 1)[1]) if clear else -1
    recover_bag(tmp_path / 'copy')
    kept = bag_info(tmp_path / 'copy')['message_count']
    judge(clear, crashed=crashed, hung=hung, lost=kept < claimed, wrong=clear and kept != claimed)
    assert not hung and not crashed, log
    assert clear, log
    assert 0 < kept == claimed < sent, (kept, claimed, sent)


@pytest.fixture
def sim_time_node(make_node):
    from rclpy.parameter import Parameter

    return make_node(parameter_overrides=[Parameter('use_sim_time', value=True)])


def test_on_simulated_time_what_comes_before_the_first_clock_is_logged_at_it(sim_time_node, make_node, ros_executor, tmp_path):
    # Before: logged at the node's time 0, so a bag recorded with --use-sim-time began in 1970 and its
    # duration was the whole epoch.
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String
    from ucika_sim.bag import BagWriter, bag_info, read_bag
    from ucika_sim.ros.recording import TopicRecorder

    talker = make_node()
    ros_executor.add_node(sim_time_node)
    ros_executor.add_node(talker)
    chatter = talker.create_publisher(String, '/early_chatter', 10)
    clock = talker.create_publisher(Clock, '/clock', 10)
    bag = BagWriter(tmp_path / 'sim', flush_period_s=0.1)
    recorder = TopicRecorder(sim_time_node, bag, ['/early_chatter'], hold_until_clock=True)
    assert spin_until(ros_executor, lambda: recorder.discover() or '/early_chatter' in recorder.subscriptions, 20)
    assert spin_until(ros_executor, lambda: chatter.get_subscription_count() > 0 and clock.get_subscription_count() > 0, 20)
    for k in range(5):
        chatter.publish(String(data=f'before {k}'))
    assert spin_until(ros_executor, lambda: recorder.held_count() == 5, 20), recorder.held_count()
    assert bag.message_count == 0  # held, not logged at 0

    def clock_runs():
        clock.publish(Clock(clock=Time(sec=100)))
        return sim_time_node.get_clock().now().nanoseconds > 0

    assert spin_until(ros_executor, clock_runs, 20)
    assert recorder.release_held() == 5 and recorder.held_count() == 0
    chatter.publish(String(data='after'))
    assert spin_until(ros_executor, lambda: bag.message_count == 6, 20)
    bag.close()
    messages = list(read_bag(tmp_path / 'sim'))
    right = [m.message.data for m in messages] == [f'before {k}' for k in range(5)] + ['after']
    right = right and all(m.time_ns == 100 * 10**9 for m in messages)
    info = bag_info(tmp_path / 'sim')
    right = right and info['start_ns'] == 100 * 10**9 and info['duration_ns'] == 0
    judge(right, wrong=not right)
    assert right, [(m.message.data, m.time_ns) for m in messages]


def test_a_second_type_on_a_recorded_topic_is_named_not_silently_dropped(make_node, ros_executor, tmp_path):
    # Before: a topic subscribed as one type ignored a later publisher of another, without a word.
    import rclpy
    from std_msgs.msg import Int32, String
    from ucika_sim.bag import BagWriter, bag_info
    from ucika_sim.ros.recording import TopicRecorder

    node, talker = make_node(), make_node('second_type_talker')
    ros_executor.add_node(node)
    ros_executor.add_node(talker)
    first = talker.create_publisher(String, '/two_types', 10)
    bag = BagWriter(tmp_path / 'mixed', flush_period_s=0.1)
    recorder = TopicRecorder(node, bag, ['/two_types'])
    assert spin_until(ros_executor, lambda: recorder.discover() or '/two_types' in recorder.subscriptions, 20)
    # The other type from another participant (another context): one participant refuses a second type.
    other_context = rclpy.Context()
    rclpy.init(context=other_context)
    try:
        second = rclpy.create_node('second_type_publisher', context=other_context).create_publisher(Int32, '/two_types', 10)
        named = spin_until(ros_executor, lambda: recorder.discover() is not None and recorder.unrecorded_types, 20)
        judge(named, wrong=not named)
        assert recorder.unrecorded_types == [('/two_types', 'std_msgs/msg/Int32')]
        assert spin_until(ros_executor, lambda: first.get_subscription_count() > 0, 20)
        first.publish(String(data='kept'))
        second.publish(Int32(data=7))
        assert spin_until(ros_executor, lambda: bag.message_count == 1, 20)
        for _ in range(3):  # named once, however often the graph is polled
            recorder.discover()
        assert recorder.unrecorded_types == [('/two_types', 'std_msgs/msg/Int32')]
    finally:
        rclpy.try_shutdown(context=other_context)
    bag.close()
    (topic,) = [t for t in bag_info(tmp_path / 'mixed')['topics'] if t['name'] == '/two_types']
    assert topic['type'] == 'std_msgs/msg/String' and topic['message_count'] == 1
