"""The memory budget of one process, and what a sample of each kind of run costs in it.

Every verb that keeps a run in memory checks its estimate against :data:`MAX_BYTES` before
anything is allocated (``ballbeam.tools._validate.samples_budget``; the gym's vector env for its
batch). The per-sample figures are measured, not guessed: ``tests/test_bad_input_memory.py``
measures them (``tracemalloc``'s peak for the Python runs, the resident set for the gym's batch,
whose MuJoCo data tracemalloc does not see: the slope between two sizes) and fails if an estimate
is below the measurement or more than 1.5x above it.
"""

from __future__ import annotations

__all__ = ["MAX_BYTES", "SIMULATE_BYTES_PER_SAMPLE", "RIG_BYTES_PER_SAMPLE", "GYM_BYTES_PER_ENV_SAMPLE",
           "GYM_BYTES_PER_ENV"]

#: the most one run (or batch) may hold: 4.8 GB, under the 8 GB of a small machine with room to spare
MAX_BYTES = 4.8e9
#: ``simulate`` (and ``render``'s simulation): nine Python float lists of the loop, the reference,
#: excitation and push lists, the estimates' rows, then the numpy columns of the Run. Measured
#: ~790 B a sample (tracemalloc, 2 s and 6 s runs at 1 kHz); 900 B leaves the allocator's slack.
SIMULATE_BYTES_PER_SAMPLE = 900.0
#: ``rig run`` on the virtual board: the loop's lists and columns, the safety layer's record and the
#: virtual board's plant. Measured ~840 B a sample (tracemalloc, as above); 1000 B with the slack.
RIG_BYTES_PER_SAMPLE = 1000.0
#: the gym's vector env: three float64 noise tracks (position, angle, input) per env and inner tick
GYM_BYTES_PER_ENV_SAMPLE = 24.0
#: the gym's vector env: one env's MjData, chain state and episode bookkeeping, beyond its noise tracks
#: (measured 9 to 21 kB an env: RSS slope over 16-288 envs of 1 s, 2 s and 20 s episodes; 30 kB with the slack)
GYM_BYTES_PER_ENV = 30e3
