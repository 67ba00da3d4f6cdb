"""The signal chain between plant and controller as identification and its fit see it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy import signal

from ballbeam.models.chain import ChainConstants
from ballbeam.models.convert import first_order_alpha

from .errors import IdentificationError

__all__ = ["LoopChain"]


@dataclass(frozen=True)
class LoopChain:
    """What lies between the plant and the controller, for identification and the fit.

    ``sensor_filter_Hz``: the position sensor's first-order analog low-pass (the logged x
    and what the controller sees are filtered); the ball block is fitted through it, and
    the closed-loop simulation filters its x. ``command_filter_Hz``, ``command_limit_V`` and
    ``amplifier_gain``: the board command path (controller volts / gain, limited, low-pass,
    times the gain), ``voltage_limit_V`` the amplifier's rail; these enter the closed-loop
    simulation only (identification uses the logged motor voltage). ``None``/inf: absent.
    """

    sensor_filter_Hz: float | None = None
    command_filter_Hz: float | None = None
    command_limit_V: float = math.inf
    amplifier_gain: float = 1.0
    voltage_limit_V: float = math.inf

    @classmethod
    def from_spec(cls, spec, flags: Mapping[str, Any] | None = None) -> "LoopChain":
        """The rig's chain from the spec's electronics; ``flags`` (a twin run's ``meta["chain"]``)
        switch elements off (keys sensor_filter, command_filter, command_limit, amplifier_limit)."""
        e = spec.electronics
        f = dict(flags or {})

        def on(k):
            return bool(f.get(k, True))
        return cls(sensor_filter_Hz=e.sensor_filter_cutoff_Hz if on("sensor_filter") else None,
                   command_filter_Hz=e.command_filter_cutoff_Hz if on("command_filter") else None,
                   command_limit_V=e.board_command_limit_V if on("command_limit") else math.inf,
                   amplifier_gain=e.amplifier_gain,
                   voltage_limit_V=e.amplifier_max_V if on("amplifier_limit") else math.inf)

    @classmethod
    def from_log(cls, spec, meta: Mapping[str, Any], mode: str = "auto", *, log_name: str = "the log") -> "LoopChain | None":
        """The chain of a logged run: ``mode`` "none" (no chain), "spec" (the rig's, all on) or
        "auto": the log's ``meta["chain"]`` flags where it has them, the rig's for a run on the
        rig, the virtual rig or the twin, else none. A log whose metadata says no chain applies
        (``chain_applies = false``: ``ballbeam import-log`` of another rig's log) has none, and
        "spec" on it is refused (ValueError): this project's filters and calibrations were not
        between that rig's plant and its log."""
        if mode not in ("auto", "spec", "none"):
            raise ValueError(f"unknown chain mode {mode!r}: auto, spec or none")
        foreign = meta.get("chain_applies") is False or meta.get("source") == "imported"
        if mode == "none":
            return None
        if foreign:
            if mode == "spec":
                raise IdentificationError(f"--chain spec: {log_name} is imported from another rig (its metadata says no "
                                          f"chain of this project applies); its filters and calibrations are that "
                                          f"rig's, not the spec's")
            return None
        if mode == "spec":
            return cls.from_spec(spec)
        flags = meta.get("chain")
        if isinstance(flags, dict):
            return cls.from_spec(spec, flags)
        if str(meta.get("source", "")).startswith(("rig", "virtual_rig", "twin")):
            return cls.from_spec(spec)
        return None

    def sensor_alpha(self, dt_s: float) -> float:
        return 0.0 if not self.sensor_filter_Hz else first_order_alpha(self.sensor_filter_Hz, dt_s)

    def command_alpha(self, dt_s: float) -> float:
        return 0.0 if not self.command_filter_Hz else first_order_alpha(self.command_filter_Hz, dt_s)

    def constants(self, dt_s: float) -> ChainConstants:
        """This chain as :class:`~ballbeam.models.chain.ChainConstants` for the closed-loop step:
        no converters, no encoder quantisation, no noise; a sensor reading 1 V per metre (the
        logged x is already in metres), the filters, limits and gain of this chain."""
        inf = math.inf
        return ChainConstants(
            length_m=1.0, sensor_gain_V=1.0, sensor_alpha=self.sensor_alpha(dt_s), adc=False, ai_range_V=inf,
            ai_lsb_V=1.0, ai_top=0, encoder=False, counts_per_rad=1.0, rad_per_count=1.0,
            command_limit_V=self.command_limit_V, command_alpha=self.command_alpha(dt_s), dac=False,
            ao_range_V=inf, ao_lsb_V=1.0, ao_top=0, amplifier_gain=self.amplifier_gain,
            amplifier_max_V=self.voltage_limit_V, position_noise_V=0.0, angle_noise_rad=0.0, input_noise_V=0.0)

    def sensor_filter(self, v: np.ndarray, dt_s: float) -> np.ndarray:
        """``v`` through the sensor's low-pass, settled at ``v[0]`` (as the rig's filter starts)."""
        a = self.sensor_alpha(dt_s)
        v = np.asarray(v, dtype=float)
        if a == 0.0:
            return v
        return signal.lfilter([1.0 - a], [1.0, -a], v, zi=[a * v[0]])[0]

    def describe(self) -> dict:
        return {"sensor_filter_Hz": self.sensor_filter_Hz, "command_filter_Hz": self.command_filter_Hz,
                "command_limit_V": self.command_limit_V if math.isfinite(self.command_limit_V) else None,
                "amplifier_gain": self.amplifier_gain,
                "voltage_limit_V": self.voltage_limit_V if math.isfinite(self.voltage_limit_V) else None}
