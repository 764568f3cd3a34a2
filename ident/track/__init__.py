"""Online estimation: Kalman / recursive least-squares tracking of the friction and load terms
over long tests, and the per-cycle specimen friction."""
