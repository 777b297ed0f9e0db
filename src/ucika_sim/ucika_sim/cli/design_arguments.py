"""Command-line flags of one design (the paper's symbols, Table 1 by default), shared by the ucika-* tools."""

from __future__ import annotations

import argparse

from ucika_sim.physics.design import TABLE1, Design


def add_design_arguments(parser: argparse.ArgumentParser) -> None:
    table = TABLE1
    parser.add_argument("--A", type=float, default=table.amplitude_rad, help="tail amplitude [rad] (Table 1: pi/60)")
    parser.add_argument("--f", type=float, default=table.frequency_hz, help="tail frequency [Hz] (Table 1: 1.502)")
    parser.add_argument("--a", type=float, default=table.body_vertical_semi_axis_m, help="body vertical semi-axis [m]")
    parser.add_argument("--b", type=float, default=table.body_horizontal_semi_axis_m, help="body horizontal semi-axis [m]")
    parser.add_argument("--l2", type=float, default=table.peduncle_length_m, help="tail peduncle length [m]")
    parser.add_argument("--L", type=float, default=table.fin_span_m, help="caudal fin span [m]")
    parser.add_argument("--CC", type=float, default=table.fin_half_chord_m, help="caudal fin half chord [m]")
    parser.add_argument("--gear-ratio", type=float, default=table.gear_ratio, help="tail gear ratio N_g (motor-driven tail; default 30)")


def design_from_arguments(args: argparse.Namespace) -> Design:
    """The design of the parsed flags; DesignError names a bad one."""
    return Design.from_symbols(args.A, args.f, args.a, args.b, args.l2, args.L, args.CC, args.gear_ratio)
