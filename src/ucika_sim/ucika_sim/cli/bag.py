"""ucika-bag: look at and repair run bags without a rosbag2 install.

    ucika-bag info BAG        # like `ros2 bag info BAG` (--json for the dict)
    ucika-bag recover BAG     # salvage a bag whose writer was killed
    ucika-bag echo BAG [-t TOPIC] [-n N]   # messages in time order
    ucika-bag analyse BAG [--compare-with-model]   # the swim's metrics, a table and plots
    ucika-bag export BAG --format csv|parquet DIR  # one table per topic
    ucika-bag fit BAG... --design D.json           # fit the model's fluid coefficients to recorded swims

Every failure ends in one line on stderr, ``ucika-bag: ...``, and a non-zero
exit status: 1 for a bag that is missing, damaged or unusable, or an OS error
(the path and the cause are named); 2 for bad arguments (argparse); 70 for a
bug in this tool.
"""

import argparse
import json
import os
import re
import sys

# The only import of the project's bag code: reading, info and recovery.
from ucika_sim import bag

from ucika_sim.bag import analyse as bag_analyse, plots as bag_plots, tables as bag_tables

EXIT_FAILED = 1
EXIT_INTERNAL = 70   # sysexits.h EX_SOFTWARE
EXIT_BROKEN_PIPE = 141   # what a shell reports for a tool killed by SIGPIPE


class _Failure(Exception):
    """A failure already worded for the user."""


def _info(args):
    info = bag.bag_info(args.bag)
    rates = _topic_rates(args.bag, info)
    for topic in info['topics']:
        topic['rate_hz'] = rates.get(topic['name'])
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(bag.format_bag_info(info))
        lines = [f"{name}: {'-' if rate is None else f'{rate:.6g} Hz'}" for name, rate in sorted(rates.items())]
        print('{:<19}'.format('Topic rates:') + ('\n' + ' ' * 19).join(lines or ['']))
    return 0


#: A rate needs this many messages, or this long a span [s]: a burst of 8 messages logged within
#: 0.2 ms is no 43 kHz stream (None: "-" in the table).
MIN_MESSAGES_FOR_A_RATE = 10
MIN_SPAN_FOR_A_RATE_S = 1.0


def _topic_rates(path, info) -> dict:
    """Mean message rate of each topic over its own first to last log time [Hz]; None for a topic of
    fewer than MIN_MESSAGES_FOR_A_RATE messages over less than MIN_SPAN_FOR_A_RATE_S."""
    spans = {}
    for topic, _type, time_ns, _data in bag.read_bag(path, decode='raw'):
        first, last, count = spans.get(topic, (time_ns, time_ns, 0))
        spans[topic] = (min(first, time_ns), max(last, time_ns), count + 1)
    rates = {t['name']: None for t in info['topics']}
    for topic, (first, last, count) in spans.items():
        span_s = (last - first) * 1e-9
        enough = count > 1 and span_s > 0 and (count >= MIN_MESSAGES_FOR_A_RATE or span_s >= MIN_SPAN_FOR_A_RATE_S)
        rates[topic] = (count - 1) / span_s if enough else None
    return rates


def _bag_topics(path) -> dict:
    return {t['name']: t['type'] for t in bag.bag_info(path)['topics']}


def _analyse(args):
    topics = _bag_topics(args.bag)
    try:
        choice = bag_analyse.choose_topics(topics, args.pose_topic, args.joint_topic, args.fin_topic, args.motor_topic)
        wanted = [t for t in (choice.pose, choice.joint, choice.fin, choice.motor) if t]
        record = bag_analyse.collect_swim(bag.read_bag(args.bag, topics=wanted), choice, args.joint_name, args.time)
        for warning in bag_analyse.check_stamps(record, choice):
            print(f'ucika-bag: warning: {_one_line(warning)}', file=sys.stderr)
        context = bag_analyse.load_context(args.bag, args.design)
        estimate = bag_analyse.estimate(record, choice, context, args.steady_start, args.time_origin)
        comparison = bag_analyse.simulate_model(context, estimate, args.model) if args.compare_with_model else None
    except bag_analyse.AnalysisError as exc:
        raise _Failure(f'{args.bag}: {exc}') from None
    if args.json:
        print(json.dumps(bag_analyse.result_dict(estimate, choice, comparison, record.warnings), indent=2))
    else:
        print(f'pose {choice.pose}, tail {choice.joint} ({args.joint_name})'
              + (f', fin force {choice.fin}' if choice.fin else '')
              + (f', motor {choice.motor}' if choice.motor else '')
              + (f'; design from {context.source}' if context.source else ''))
        print(bag_analyse.format_table(estimate, comparison))
    if args.plots != '':
        folder = args.plots or os.path.join(os.path.dirname(os.path.abspath(args.bag)),
                                            os.path.basename(os.path.normpath(args.bag)) + '_analysis')
        paths = bag_plots.write_plots(folder, record, estimate, comparison)
        print(f'plots: {", ".join(str(p) for p in paths)}', file=sys.stderr if args.json else sys.stdout)
    return 0


#: Most fits the input bootstrap of ``ucika-bag fit`` may ask for (each costs about a fit).
MAX_BOOTSTRAP = 100


def _fit_names(text):
    """A comma list of coefficients to fit, by field name or symbol (C_D0, C_Dn, k_B, C_Dp)."""
    from ucika_sim.physics.identification import FIT_PARAMETERS

    by_symbol = {symbol.lower(): name for name, (symbol, _lo, _hi) in FIT_PARAMETERS.items()}
    names = []
    for item in filter(None, (part.strip() for part in text.split(','))):
        name = item if item in FIT_PARAMETERS else by_symbol.get(item.lower())
        if name is None:
            raise argparse.ArgumentTypeError(f'{item!r} is not a coefficient to fit: choose from '
                                             + ', '.join(f'{s} ({n})' for n, (s, _a, _b) in FIT_PARAMETERS.items()))
        names.append(name)
    if not names or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f'{text!r}: name each coefficient once')
    return tuple(names)


def _positive(text):
    value = float(text)
    if not (value > 0 and value < float('inf')):
        raise argparse.ArgumentTypeError(f'{text!r} is invalid: must be finite and > 0')
    return value


def _fit(args):
    from ucika_sim.bag import fit as bag_fit
    from ucika_sim.physics.identification import FitError

    if args.bootstrap > MAX_BOOTSTRAP:
        raise _Failure(f'--bootstrap {args.bootstrap} is more than {MAX_BOOTSTRAP} fits')
    for path in [*args.bag, *args.hold_out]:
        bag.bag_info(path)  # a missing or damaged bag is named before any work
    try:
        report = bag_fit.run_fit(args.bag, args.design, args.fit, tuple(args.hold_out), args.segment, args.position_noise,
                                 args.angle_noise, args.skip, args.pose_topic, args.joint_topic, args.joint_name,
                                 motor=not args.no_motor, motor_topic=args.motor_topic, input_replicates=args.bootstrap)
    except (bag_analyse.AnalysisError, FitError) as exc:
        raise _Failure(str(exc)) from None
    folder = args.output or os.path.join(os.path.dirname(os.path.abspath(args.bag[0])),
                                         os.path.basename(os.path.normpath(args.bag[0])) + '_fit')
    paths = bag_fit.write_outputs(report, folder)
    if args.json:
        print(paths[0].read_text(), end='')
    else:
        print(bag_fit.markdown(report))
    print(f'fit: {", ".join(str(p) for p in paths)}', file=sys.stderr if args.json else sys.stdout)
    return 0


def _export(args):
    topics = _bag_topics(args.bag)
    unknown = [t for t in args.topic or [] if t not in topics]
    if unknown:
        raise _Failure(f'{args.bag}: no topic {", ".join(unknown)} in this bag '
                       f'(its topics: {", ".join(sorted(topics)) or "none"})')
    tables = bag_tables.topic_tables(bag.read_bag(args.bag, topics=args.topic or None))
    try:
        paths = bag_tables.write_tables(tables, args.dir, args.format)
    except ValueError as exc:
        raise _Failure(f'{args.bag}: {exc}') from None
    for path, (topic, table) in zip(paths, tables.items()):
        print(f'{topic}: {len(table)} rows, {len(table.columns)} columns -> {path}')
    return 0


def _recover(args):
    result = bag.recover_bag(args.bag, keep_damaged=not args.no_backup)
    for problem in result.problems:
        print(f'lost: {problem}')
    for path in result.rebuilt_files:
        print(f'rebuilt: {path}')
    print(f'{result.message_count} messages in {result.path} '
          f'({result.salvaged_messages} salvaged from damaged files)')
    return 0


def _echo(args):
    # bag_info checks the files against metadata.yaml first, so a damaged bag is
    # reported as such instead of printing whatever part of it still reads
    info = bag.bag_info(args.bag)
    counts = {t['name']: t['message_count'] for t in info['topics']}
    if args.topic:
        unknown = [t for t in args.topic if t not in counts]
        if unknown:
            have = ', '.join(sorted(counts)) or 'none'
            raise _Failure(f'{args.bag}: no topic {", ".join(unknown)} in this bag '
                           f'(its topics: {have})')
        expected = sum(counts[t] for t in set(args.topic))
    else:
        expected = info['message_count']
    if args.n is not None:
        expected = min(expected, args.n)
    shown = 0
    for topic, type_name, time_ns, msg in bag.read_bag(args.bag, topics=args.topic or None):
        if shown >= expected:
            break
        print(f'{time_ns} {topic} [{type_name}] {msg}')
        shown += 1
    if shown != expected:
        raise _Failure(f'{args.bag}: read {shown} of the {expected} messages the bag '
                       f'lists; damaged: run ucika-bag recover {args.bag}')
    return 0


def _count(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a whole number') from None
    if value < 0:
        raise argparse.ArgumentTypeError(f'{value} is negative; give a count >= 0')
    return value


def _one_line(text) -> str:
    return ' '.join(str(text).split())


def _message(exc, args) -> str:
    """The one line that explains ``exc`` (a bag or OS error) for the bag in ``args``."""
    if isinstance(exc, bag.BagCorruptError):
        if exc.recoverable and args.command != 'recover':
            return f'{exc.path}: {exc.problem}; damaged: run ucika-bag recover {args.bag}'
        # the library's hints name the Python call; here the command is what to run
        hint = re.sub(r"recover_bag\(('[^']*'|\"[^\"]*\")\)",
                      lambda m: f'ucika-bag recover {m.group(1)[1:-1]}', exc.hint)
        return f'{exc.path}: {exc.problem}; {hint}'
    if isinstance(exc, bag.BagError):
        return str(exc)
    # an OSError: name the path and the cause, not Python's [Errno n] form
    cause = exc.strerror or str(exc)
    if exc.filename is None:
        return f'{args.bag}: {cause}' if exc.strerror else cause
    path = os.fsdecode(exc.filename)
    if exc.filename2 is not None:
        path += f' -> {os.fsdecode(exc.filename2)}'
    return f'{path}: {cause}'


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line like every other failure."""

    def error(self, message):
        self.exit(2, f'ucika-bag: {_one_line(message)} (see {self.prog} -h)\n')


def main(argv=None):
    parser = _Parser(prog='ucika-bag', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('info', help='summary of a bag folder or .mcap file')
    p.add_argument('bag')
    p.add_argument('--json', action='store_true', help='print the bag_info() dict as JSON')
    p.set_defaults(func=_info)
    p = sub.add_parser('recover', help='rebuild files a killed writer left without a footer')
    p.add_argument('bag')
    p.add_argument('--no-backup', action='store_true',
                   help='do not keep the damaged originals as *.damaged')
    p.set_defaults(func=_recover)
    p = sub.add_parser('echo', help='print messages in time order')
    p.add_argument('bag')
    p.add_argument('-t', '--topic', action='append', help='only this topic (repeatable)')
    p.add_argument('-n', type=_count, default=None, help='at most N messages (N >= 0)')
    p.set_defaults(func=_echo)
    p = sub.add_parser('analyse', help="a swim's metrics (tail, speed, Strouhal, forces), a table and plots")
    p.add_argument('bag')
    p.add_argument('--pose-topic', help='body pose: PoseStamped, Odometry, ... (default: the only one, or */pose)')
    p.add_argument('--joint-topic', help='tail joint: sensor_msgs/JointState (default: the only one, or */joint_states)')
    p.add_argument('--joint-name', default=bag_analyse.DEFAULT_JOINT_NAME,
                   help='the tail joint in the JointState (default tail_joint; a single joint is taken whatever its name)')
    p.add_argument('--fin-topic', help='fin force: WrenchStamped (default: the only one, if any)')
    p.add_argument('--motor-topic', help='motor driver state: ucika_msgs/MotorState (default: the only one, if any)')
    p.add_argument('--time', choices=('stamp', 'log'), default='stamp',
                   help="time base: the messages' header stamps (default) or the bag's log times")
    p.add_argument('--steady-start', type=float, default=None,
                   help="start of the steady window [s from the time origin] (default: the run's, else half the record)")
    p.add_argument('--time-origin', type=float, default=None,
                   help='time of the swim start [s, in the chosen time base] (default: the first pose)')
    p.add_argument('--design', help="the swim's design: a run's summary.json or a JSON object of design fields "
                                    "(default: the summary.json of the run folder holding the bag)")
    p.add_argument('--compare-with-model', action='store_true',
                   help="simulate the same design with the project's evaluator and show both")
    p.add_argument('--model', choices=('paper', 'physical'), default=None,
                   help="model for --compare-with-model (default: the run's, else paper)")
    p.add_argument('--plots', default=None,
                   help="folder for the PNG plots (default: BAG_analysis beside the bag; '' for none)")
    p.add_argument('--json', action='store_true', help='print the result as JSON')
    p.set_defaults(func=_analyse)
    p = sub.add_parser('fit', help="the physical model's fluid coefficients from recorded swims (output-error least squares)")
    p.add_argument('bag', nargs='+', help='bags of swims to fit (pose and tail joint recorded)')
    p.add_argument('--design', help="the robot's design: a run's summary.json or a JSON object of design fields "
                                    "(default: the summary.json of the run folder holding the first bag)")
    p.add_argument('--fit', type=_fit_names, default=('fin_profile_drag_coefficient', 'fin_crossflow_drag_coefficient', 'body_drag_factor'),
                   help='coefficients to fit, comma separated: C_D0, C_Dn, k_B, C_Dp (default C_D0,C_Dn,k_B)')
    p.add_argument('--hold-out', action='append', default=[], metavar='BAG',
                   help='a bag only scored, not fitted (repeatable; default: every fourth segment of the fitted bags)')
    p.add_argument('--segment', type=_positive, default=6.0, metavar='S', help='segment length of the multiple shooting [s] (default 6)')
    p.add_argument('--skip', type=float, default=0.5, metavar='S', help='time left out at each record start [s] (default 0.5)')
    p.add_argument('--position-noise', type=_positive, default=0.001, metavar='M', help='pose noise [m] (default 0.001)')
    p.add_argument('--angle-noise', type=_positive, default=0.002, metavar='RAD', help='tail angle noise [rad] (default 0.002)')
    p.add_argument('--pose-topic', help='body pose: PoseStamped, Odometry, ... (default: the only one, or */pose)')
    p.add_argument('--joint-topic', help='tail joint: sensor_msgs/JointState (default: the only one, or */joint_states)')
    p.add_argument('--joint-name', default=bag_analyse.DEFAULT_JOINT_NAME, help='the tail joint in the JointState (default tail_joint)')
    p.add_argument('--motor-topic', help='motor driver state: ucika_msgs/MotorState (default: the only one, if any); '
                                         'with one, R, k_t = k_e, eta_g and i0 are fitted too')
    p.add_argument('--bootstrap', type=_count, default=8, metavar='N',
                   help="fits to redrawn tail inputs for the input's share of the uncertainty (default 8; 0 or 1: none)")
    p.add_argument('--no-motor', action='store_true', help='fit no motor coefficients even where a motor state is recorded')
    p.add_argument('-o', '--output', help='folder for fit.json, fit.md, fitted_parameters.yaml, fit.png (default BAG_fit beside the first bag)')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    p.set_defaults(func=_fit)
    p = sub.add_parser('export', help='one table per topic (CSV or parquet), flattened field names')
    p.add_argument('bag')
    p.add_argument('dir', help='folder for the tables (created)')
    p.add_argument('--format', choices=bag_tables.FORMATS, default='csv')
    p.add_argument('-t', '--topic', action='append', help='only this topic (repeatable)')
    p.set_defaults(func=_export)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:
        # the reader went away (`ucika-bag echo BAG | head`): not an error to report;
        # stdout is pointed at devnull so the interpreter's final flush stays quiet
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass   # stdout is not a file descriptor (captured): nothing to silence
        return EXIT_BROKEN_PIPE
    except _Failure as exc:
        print(f'ucika-bag: {_one_line(exc)}', file=sys.stderr)
        return EXIT_FAILED
    except (bag.BagError, OSError) as exc:
        print(f'ucika-bag: {_one_line(_message(exc, args))}', file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print('ucika-bag: interrupted', file=sys.stderr)
        return 130
    except Exception as exc:   # a bug: still one line, and a status that says so
        print(f'ucika-bag: internal error on {args.bag}: {type(exc).__name__}: '
              f'{_one_line(exc)}', file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == '__main__':
    sys.exit(main())
