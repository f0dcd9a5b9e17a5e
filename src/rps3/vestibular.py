"""Vestibular models: what a seated occupant perceives of a specific force and an angular rate.

Used to judge motion cueing (rps3.cueing_quality): the vehicle's motion and the platform's motion
go through the same models, and the perceived signals are compared.

* Otolith organs (specific force), Young & Meiry 1968, "A revised dynamic otolith model",
  Aerospace Medicine 39, as used by Reid & Nahon 1985 (UTIAS Report 296) and Telban & Cardullo
  2005 (NASA CR-2005-213747):

      f_perceived / f = K (tau_a s + 1) / ((tau_L s + 1)(tau_S s + 1)),
      K = 0.4, tau_a = 13.2 s, tau_L = 5.33 s, tau_S = 0.66 s

  A sustained specific force is perceived with the static gain K; between 1/tau_L and 1/tau_S
  (0.03-0.24 Hz) the gain is about K tau_a / tau_L = 0.99, i.e. perceived as it is.
* Semicircular canals (angular rate), the torsion-pendulum model of Fernandez & Goldberg 1971
  (J. Neurophysiol. 34) with adaptation, in the form and with the constants of Telban & Cardullo
  2005:

      w_perceived / w = tau_L tau_a s^2 / ((tau_L s + 1)(tau_S s + 1)(tau_a s + 1)),
      tau_L = 5.73 s, tau_S = 0.005 s, tau_a = 80 s

  a band-pass: a sustained rotation is not perceived (static gain 0: the canals "wash out" by
  themselves), and between 1/tau_L and 1/tau_S (0.03-30 Hz) the gain is about 1.

Each model is an :class:`LtiModel` (continuous transfer function, exact ZOH discretisation);
:func:`perceive` filters a whole series. :data:`THRESHOLDS` are the perception thresholds of
Reid & Nahon 1985 (0.17 / 0.17 / 0.28 m/s^2, 3.0 / 3.6 / 2.6 deg/s), with which
:func:`cue_errors` counts false and missed cues.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OTOLITH_YOUNG_MEIRY = {"gain": 0.4, "tau_a": 13.2, "tau_l": 5.33, "tau_s": 0.66}
#: perception thresholds of the perceived signals as Reid & Nahon 1985 tabulate them: specific
#: force x, y, z (m/s^2) and angular rate roll, pitch, yaw (3.0, 3.6, 2.6 deg/s)
THRESHOLDS = (0.17, 0.17, 0.28, np.radians(3.0), np.radians(3.6), np.radians(2.6))
CANAL_TELBAN_CARDULLO = {"tau_l": 5.73, "tau_s": 0.005, "tau_a": 80.0}


@dataclass(frozen=True)
class LtiModel:
    """A SISO transfer function num(s)/den(s) (highest power first), applied per channel."""
    num: tuple
    den: tuple
    name: str

    def frequency_response(self, frequency_hz) -> np.ndarray:
        s = 2j * np.pi * np.asarray(frequency_hz, float)
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    @property
    def static_gain(self) -> float:
        return float(self.num[-1] / self.den[-1])

    def discretise(self, dt: float):
        """(A, B, C, D) of the exact ZOH discretisation at step ``dt``."""
        from scipy.signal import cont2discrete, tf2ss
        a, b, c, d = tf2ss(self.num, self.den)
        ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), dt, method="zoh")
        return ad, bd, cd, dd

    def filter(self, signal, dt: float) -> np.ndarray:
        """Filter ``signal`` ((N,) or (N, m): each column a channel), from rest (the exact ZOH
        discretisation as a difference equation)."""
        from scipy.signal import cont2discrete, lfilter
        num, den, _ = cont2discrete((self.num, self.den), dt, method="zoh")
        return lfilter(np.ravel(num), den, np.asarray(signal, float), axis=0)


def otolith_model(gain: float = OTOLITH_YOUNG_MEIRY["gain"], tau_a: float = OTOLITH_YOUNG_MEIRY["tau_a"],
                  tau_l: float = OTOLITH_YOUNG_MEIRY["tau_l"], tau_s: float = OTOLITH_YOUNG_MEIRY["tau_s"]) -> LtiModel:
    """Young & Meiry 1968 otolith model: K (tau_a s + 1) / ((tau_L s + 1)(tau_S s + 1))."""
    return LtiModel((gain * tau_a, gain), tuple(np.polymul([tau_l, 1.0], [tau_s, 1.0])), "otolith")


def canal_model(tau_l: float = CANAL_TELBAN_CARDULLO["tau_l"], tau_s: float = CANAL_TELBAN_CARDULLO["tau_s"],
                tau_a: float = CANAL_TELBAN_CARDULLO["tau_a"]) -> LtiModel:
    """Semicircular canals (Fernandez & Goldberg 1971 with adaptation, Telban & Cardullo 2005):
    tau_L tau_a s^2 / ((tau_L s + 1)(tau_S s + 1)(tau_a s + 1))."""
    den = np.polymul(np.polymul([tau_l, 1.0], [tau_s, 1.0]), [tau_a, 1.0])
    return LtiModel((tau_l * tau_a, 0.0, 0.0), tuple(den), "canal")


def perceive(specific_force, angular_rate, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Perceived specific force (N,3) and angular rate (N,3) of the occupant, head frame.

    The otolith acts on the deviation from 1 g upright as well as on g itself (it is linear), so
    the series is filtered as given, from rest at its first sample (the filters' states are
    initialised to their steady state for the first value: no start transient).
    """
    f = np.asarray(specific_force, float)
    w = np.asarray(angular_rate, float)
    oto, canal = otolith_model(), canal_model()
    f0 = f[0]
    # start at steady state: filter the deviation from the first sample, add its static response
    perceived_f = oto.filter(f - f0, dt) + oto.static_gain * f0
    perceived_w = canal.filter(w - w[0], dt) + canal.static_gain * w[0]
    return perceived_f, perceived_w


def cue_errors(vehicle, platform, threshold: float) -> dict:
    """Perceived vehicle against perceived platform on one channel, judged at a perception
    threshold: ``false_cue_share``, the share of the time the platform's motion is perceived
    (|p| > threshold) while the vehicle's is not, or with the opposite sign; ``missed_cue_share``,
    the share of the time the vehicle's is perceived and the platform's is not."""
    v, p = np.asarray(vehicle, float), np.asarray(platform, float)
    felt_v, felt_p = np.abs(v) > threshold, np.abs(p) > threshold
    false = felt_p & (~felt_v | (np.sign(p) != np.sign(v)))
    missed = felt_v & ~felt_p
    return {"false_cue_share": float(np.mean(false)), "missed_cue_share": float(np.mean(missed))}
