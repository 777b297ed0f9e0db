"""Designs the model tests share: a tail its motor cannot drive and one it drives with ease."""

import math

from ucika_sim.physics.design import TABLE1

#: Table 1 with a 25 deg, 4.5 Hz stroke on a large fin: the 30:1 gearmotor saturates, falls behind
#: the command and runs its current beyond the continuous rating.
UNDRIVABLE_TAIL = TABLE1.replace(amplitude_rad=math.radians(25), frequency_hz=4.5, fin_span_m=0.38,
                                 fin_half_chord_m=0.12)
#: Table 1 at 150:1: the motor tracks the command without reaching its limits.
EASY_TAIL = TABLE1.replace(gear_ratio=150.0)
