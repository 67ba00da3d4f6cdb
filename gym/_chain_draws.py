"""The chain side of the randomisation: a sub-env's sensor gain and its converters' and encoder's resolution.

As a robustness study's chunk builds its chain (``twin/robustness/chunk.py``, the families
``parameters`` and ``quantisation``): coarser converters and encoder
(:meth:`~ballbeam.models.chain.ChainConstants.with_resolution`) change the
:class:`~ballbeam.models.chain.ChainConstants` of the chain *and* of the calibration (the
controller's side is calibrated for the coarser resolution), while a sensor gain off its
nominal is the plant's sensor only (``models.chain.chain_steps``'s ``sensor_gain_factor``: the
calibration keeps the nominal gain), its noise the nominal sensor's. The same functions serve one env
(ints and floats) and the batch (arrays over the sub-envs), so both compute the same numbers.
"""

from __future__ import annotations

__all__ = ["nominal_resolution"]


def nominal_resolution(spec) -> tuple[int, int, int]:
    """(DAC bits, ADC bits, encoder counts per revolution) of the spec."""
    e = spec.electronics
    return int(e.board_ao_bits), int(e.board_ai_bits), int(spec.counts_per_rev)
