"""The bounds every configuration input is held to, each with the reason for its value.

A parameter file is input like any other: it may be truncated, hostile or simply a mistake.  The
loaders promise to return a valid configuration or raise :class:`~roboloc.errors.ConfigError`,
and to do either quickly and in little memory.  The structural bounds below keep reading a file
cheap; the value bounds keep every accepted number within what the filter's arithmetic (and its
nanosecond clock) can carry.  docs/reliability.md lists them for users.
"""

from __future__ import annotations

__all__ = [
    "MAX_COVARIANCE_MAGNITUDE",
    "MAX_DURATION",
    "MAX_FILE_BYTES",
    "MAX_FREQUENCY",
    "MAX_GATE_PROBABILITY",
    "MAX_GRAVITY",
    "MAX_NESTING_DEPTH",
    "MAX_STATE_MAGNITUDE",
    "MAX_SUBSTITUTED_LENGTH",
    "MAX_UKF_ALPHA",
    "MAX_UKF_KAPPA_BETA",
    "MAX_YAML_NODES",
    "MIN_FREQUENCY",
]

MAX_FILE_BYTES = 512 * 1024
"""Largest parameter, launch, text or map file read (512 KiB).  The peer's largest template is
18 kB; PyYAML's pure-Python reader takes 2-4 s per MiB of dense YAML on a busy 2-core machine,
so this keeps any file near 2 s.  It must also be a regular file, so that /dev/zero or a fifo
cannot be read forever."""

MAX_YAML_NODES = 25_000
"""Most YAML nodes one document may hold, counted after alias expansion (``*a`` counts as
every node of what ``&a`` names).  A peer config has under 1,000 and a map of 4,000 landmarks
about 20,000; reading costs 40-80 us per node, so this keeps the worst document near 2 s and
stops "billion laughs" documents, whose few bytes expand to billions of nodes that every later
walk over the parameters would visit."""

MAX_NESTING_DEPTH = 64
"""Deepest nesting of YAML collections or launch-file elements.  Real files nest under 10
levels (namespaces, a node, ``ros__parameters``, a nested parameter); the readers recurse, and
64 levels stay far below Python's recursion limit (1,000 frames)."""

MAX_SUBSTITUTED_LENGTH = MAX_FILE_BYTES
"""Longest text a launch-file attribute may become through ``$(arg ...)`` substitutions: args
that use other args twice double at each step, and 40 such args would otherwise ask for a
terabyte."""

MIN_FREQUENCY = 1e-9
"""Lowest ``frequency`` (Hz): its period, the default ``sensor_timeout``, must be a valid
duration (see :data:`MAX_DURATION`)."""

MAX_FREQUENCY = 1000.0
"""Highest ``frequency`` (Hz) of a filter or navsat transform.  The filter publishes (and
offline stores) one estimate per period, so 1e9 Hz made the tick loop run for ever; 1 kHz is
the rate of the fastest IMUs, and ticking faster than any sensor only predicts."""

MAX_DURATION = 1e9
"""Longest duration or time offset (s, about 31 years) of a timeout, delay, history length or
diagnostic period.  Stamps are also handled as int64 nanoseconds, which end at 9.2e9 s."""

MAX_STATE_MAGNITUDE = 1e9
"""Largest magnitude of an ``initial_state`` entry and of a landmark coordinate or lever arm
(m, rad, m/s, rad/s, m/s^2).  Earth-fixed coordinates stay below 1e7 m; squares of 1e9 and
their sums stay far from the float limit (1.8e308), which 1e300 overflowed at once."""

MAX_COVARIANCE_MAGNITUDE = 1e12
"""Largest magnitude of an entry of ``process_noise_covariance``,
``initial_estimate_covariance`` and the other variances (a standard deviation of 1e6: 1,000 km
or a million radians, beyond any real uncertainty).  The filter multiplies covariances with
each other and with innovations; entries of 1e300 overflowed in the first update."""

MAX_GRAVITY = 1000.0
"""Largest ``gravitational_acceleration`` (m/s^2, about 100 g); it is subtracted from every IMU
acceleration."""

MAX_UKF_ALPHA = 1.0
"""Largest UKF ``alpha``.  The unscented transform's spread is defined for 0 < alpha <= 1
(Wan and van der Merwe); alpha = 1e300 overflowed ``alpha^2 (n + kappa)``."""

MAX_UKF_KAPPA_BETA = 1000.0
"""Largest magnitude of the UKF's ``kappa`` and ``beta`` (usually 0 or 3 - n, and 2): they enter
the sigma-point weights linearly, and huge values make the weighted covariance overflow."""

MAX_GATE_PROBABILITY = 0.1
"""Largest ``default_*_rejection_probability``: the chance that the default gate rejects a
measurement that agrees with its covariance.  A gate that rejects one good measurement in ten
already starves the filter; the defaults are 1e-9 (on) and 0 (off)."""
