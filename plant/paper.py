"""The paper's experiment in numbers, in one place.

Every default that comes from the seed paper (section 2.2 for the design,
section 4 for the experiment) is defined here once and imported wherever it
is used: the scenario, the controller, the studies and the analysis. A
number the paper leaves open and the project chose is marked so.

References
----------
The seed paper, "Improving the control performance of a real-time
distributed control system under variable sampling to actuation delay",
sections 2.2 (pole placement), 3 (RLS) and 4 (experiments).
"""

from __future__ import annotations

__all__ = [
    "N_SAMPLES",
    "HALF_PERIOD",
    "REFERENCE_AMPLITUDE",
    "FORGETTING_FACTOR",
    "P0",
    "INITIAL_POLE",
    "U_LIMITS",
    "FIRST_ORDER_DESIGN",
    "SECOND_ORDER_DESIGN",
    "GAM_SHAPE",
    "GAM_SCALE",
    "RD75_BOUND",
]

#: Samples per run: to t = 232.4 s (first order, h = 2.8 s) and 27.4 s
#: (second order, h = 0.33 s).
N_SAMPLES = 83

#: Samples per half period of the square-wave reference (+1 first).
HALF_PERIOD = 30

#: Amplitude of the square wave (a negative value starts with the lower half).
REFERENCE_AMPLITUDE = 1.0

#: RLS forgetting factor (section 3).
FORGETTING_FACTOR = 0.99

#: Initial RLS covariance scale, ``P0 = P0 I`` (the project's choice).
P0 = 100.0

#: Pole of the initial estimate ``A(q^-1) = 1 - 0.5 q^-1`` (the project's choice).
INITIAL_POLE = 0.5

#: Actuator range; the controller clips ``u`` to it (the project's choice:
#: wide enough never to act in the paper's runs).
U_LIMITS = (-1000.0, 1000.0)

#: First-order design (rad/s): closed-loop pole and observer pole.
FIRST_ORDER_DESIGN = {"pole": -0.2, "observer": -0.4}

#: Second-order design: closed-loop ``w_m`` (rad/s), ``zeta_m``; observer ``w_o``, ``zeta_o``.
SECOND_ORDER_DESIGN = {"w_m": 1.8, "zeta_m": 0.7, "w_o": 3.6, "zeta_o": 0.7}

#: ``gam`` delay: ``tau = h (1 - X)``, ``X ~ Gamma(GAM_SHAPE, GAM_SCALE)``
#: truncated to ``[ref, h)`` (the paper names no parameters: the project's choice).
GAM_SHAPE = 2.0
GAM_SCALE = 0.12

#: ``rd75``: the variable part spans 75 % of ``h``.
RD75_BOUND = 0.75
