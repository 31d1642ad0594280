"""The disk disturbances of the spin stand: repeatable run-out, windage torque noise, track
bias and drift, and measurement noise, one seeded realisation at a time.

Amplitudes from the NSS HDD benchmark, converted to the stand's sample rate at constant power
spectral density (:mod:`hdd_plant.spinstand.params`). Units: um, s; accelerations in um/s^2.
No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_plant.spinstand.params import DRIFT_FREQUENCIES_HZ, SpinStandParams

__all__ = ['SpinDisk']


class SpinDisk:
    """The disk disturbances of one seeded realisation: RRO r(k), windage w(k), noise n(k).

    Three independent streams spawned from ``SeedSequence(seed)`` (run-out phases, windage,
    noise), each ``Generator(PCG64(child))``. Per-sample draws (:meth:`windage_um_s2`,
    :meth:`noise_um`) and the bulk :meth:`sequences` give identical values.

    Parameters
    ----------
    params : SpinStandParams
        Switches, seed and amplitudes.
    """

    def __init__(self, params: SpinStandParams) -> None:
        self.params = params
        self._omega = tuple(2.0 * math.pi * f for f in params.rro_frequencies_hz)
        self.reset()

    def reset(self) -> None:
        """Restart the realisation: draw the RRO phases, rewind the noise streams."""
        p = self.params
        # A fourth child for the drift: spawn keys 0-2 (and so every earlier realisation) stay.
        rro_ss, wind_ss, noise_ss, drift_ss = np.random.SeedSequence(p.seed).spawn(4)
        rng_rro = np.random.Generator(np.random.PCG64(rro_ss))
        self.phases = tuple(2.0 * math.pi * float(x) for x in
                            rng_rro.random(len(p.rro_amplitudes_um)))
        self._wind = np.random.Generator(np.random.PCG64(wind_ss))
        self._noise = np.random.Generator(np.random.PCG64(noise_ss))
        self._sw = p.windage_sigma_um_s2
        self._sn = p.noise_sigma_um
        rng_drift = np.random.Generator(np.random.PCG64(drift_ss))
        self.drift_phases = tuple(2.0 * math.pi * float(x) for x in
                                  rng_drift.random(len(DRIFT_FREQUENCIES_HZ)))
        scale = p.torque_scale
        self._bias = p.track_bias_um_s2 * scale if p.track_bias else 0.0
        # Equal amplitudes; the RMS of a sum of unit sines is sqrt(n / 2).
        self._drift_a = (p.drift_rms_um_s2 * scale / math.sqrt(0.5 * len(DRIFT_FREQUENCIES_HZ))
                         if p.drift else 0.0)
        self._drift_w = tuple(2.0 * math.pi * f for f in DRIFT_FREQUENCIES_HZ)

    def rro_um(self, k: int) -> float:
        """Run-out r(k) = sum_h A_h sin(omega_h t_k + phi_h), um (0 when switched off)."""
        if not self.params.rro_in_measurement:
            return 0.0
        t = k * self.params.ts_s
        r = 0.0
        for a, w, ph in zip(self.params.rro_amplitudes_um, self._omega, self.phases,
                            strict=True):
            r += a * math.sin(w * t + ph)
        return r

    def windage_um_s2(self) -> float:
        """Next windage acceleration w(k), um/s^2 (held over one sample)."""
        return self._sw * float(self._wind.standard_normal()) if self.params.windage else 0.0

    def torque_um_s2(self, k: int) -> float:
        """Torque disturbance of sample k as acceleration: windage w(k) (next draw) + track
        bias + drift(t_k), um/s^2."""
        w = self.windage_um_s2()
        if self._bias != 0.0:
            w = w + self._bias
        if self._drift_a != 0.0:
            t = k * self.params.ts_s
            dr = 0.0
            for om, ph in zip(self._drift_w, self.drift_phases, strict=True):
                dr += math.sin(om * t + ph)
            w = w + self._drift_a * dr
        return w

    def noise_um(self) -> float:
        """Next measurement noise n(k), um."""
        return self._sn * float(self._noise.standard_normal()) if self.params.noise else 0.0

    def sequences(self, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """r, w, n for k = 0 .. n_steps - 1 at once (after a :meth:`reset`).

        Returns
        -------
        rro_um, windage_um_s2, noise_um : ndarray, shape (n_steps,)
            Run-out in y, torque disturbance (windage + track bias + drift, as
            :meth:`torque_um_s2`), measurement noise.
        """
        p = self.params
        k = np.arange(n_steps)
        r = np.zeros(n_steps)
        if p.rro_in_measurement:
            t = k * p.ts_s
            for a, w, ph in zip(p.rro_amplitudes_um, self._omega, self.phases, strict=True):
                r += a * np.sin(w * t + ph)
        w = self._sw * self._wind.standard_normal(n_steps) if p.windage else np.zeros(n_steps)
        n = self._sn * self._noise.standard_normal(n_steps) if p.noise else np.zeros(n_steps)
        if self._bias != 0.0:
            w = w + self._bias
        if self._drift_a != 0.0:
            t = k * p.ts_s
            dr = np.zeros(n_steps)
            for om, ph in zip(self._drift_w, self.drift_phases, strict=True):
                dr += np.sin(om * t + ph)
            w = w + self._drift_a * dr
        return r, w, n
