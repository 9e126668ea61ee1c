"""Our unicycle Command (v, omega) to the simulator's [left, right] wheel duties.

gym-duckietown integrates duckietown_world's DB18 PWM dynamics: first-order
lags driven by the duties,

    dv/dt = -u1 v + u_alpha_r r + u_alpha_l l
    dw/dt = -w1 w + w_alpha_r r - w_alpha_l l

(u2, u3, w2, w3 are zero in the nominal model). Inverting the steady state
gives the duties that settle at the commanded (v, omega); the robot then
reaches it with the model's own lag (time constants 1/u1 and 1/w1, plus the
simulator's 0.15 s command delay). Duties saturate at +-1, which caps the
robot at about 0.6 m/s and 7.5 rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class WheelModel:
    u1: float = 5.0
    w1: float = 4.0
    u_alpha_r: float = 1.5
    u_alpha_l: float = 1.5
    w_alpha_r: float = 15.0
    w_alpha_l: float = 15.0

    @classmethod
    def nominal(cls) -> "WheelModel":
        """The parameters of the model the simulator integrates (DB18 nominal)."""
        from duckietown_world.world_duckietown.pwm_dynamics import get_DB18_nominal

        p = get_DB18_nominal(delay=0)
        return cls(p.u1, p.w1, p.u_alpha_r, p.u_alpha_l, p.w_alpha_r, p.w_alpha_l)

    def wheels(self, linear_mps: float, angular_radps: float) -> tuple[float, float]:
        """(left, right) duties in [-1, 1] whose steady state is (v, omega)."""
        # Solve [ua_r ua_l; wa_r -wa_l] [r; l] = [u1 v; w1 w].
        a, b = self.u_alpha_r, self.u_alpha_l
        c, d = self.w_alpha_r, -self.w_alpha_l
        e, f = self.u1 * linear_mps, self.w1 * angular_radps
        det = a * d - b * c
        right = (e * d - b * f) / det
        left = (a * f - c * e) / det
        return _clip(left), _clip(right)

    def unicycle(self, left: float, right: float) -> tuple[float, float]:
        """Steady-state (v, omega) of given duties: the inverse of ``wheels``."""
        left, right = _clip(left), _clip(right)
        v = (self.u_alpha_r * right + self.u_alpha_l * left) / self.u1
        w = (self.w_alpha_r * right - self.w_alpha_l * left) / self.w1
        return v, w


def _clip(x: float) -> float:
    return max(-1.0, min(1.0, float(x)))
