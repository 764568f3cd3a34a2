"""Online estimation: Kalman / recursive least-squares tracking of the friction and load terms
over long tests, and the per-cycle specimen friction.

Modules (import from them; docs/tracking.md): ``kalman`` (random-walk KF = RLS with
forgetting, EKF; filterpy's arithmetic in JAX), ``data`` (the tracked regressor columns of a
log, the excitation gate, mu_h from c_F), ``tracker`` (change alarm, per-cycle fits and
Cramer-Rao bounds, resumable state), ``stream`` (block logs in constant memory, resume,
the per-cycle table and plots: ``hipsim track``).
"""
