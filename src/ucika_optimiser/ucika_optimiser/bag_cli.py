"""ucika-bag: look at and repair run bags without a rosbag2 install.

    ucika-bag info BAG        # like `ros2 bag info BAG` (--json for the dict)
    ucika-bag recover BAG     # salvage a bag whose writer was killed
    ucika-bag echo BAG [-t TOPIC] [-n N]   # messages in time order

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

from ucika_sim import bag

EXIT_FAILED = 1
EXIT_INTERNAL = 70   # sysexits.h EX_SOFTWARE
EXIT_BROKEN_PIPE = 141   # what a shell reports for a tool killed by SIGPIPE


class _Failure(Exception):
    """A failure already worded for the user."""


def _info(args):
    info = bag.bag_info(args.bag)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(bag.format_bag_info(info))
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
