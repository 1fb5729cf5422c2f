"""Time scipy's dblquad for the Coulomb load of one twist, same case as the Rust bench."""
import math, time
from scipy.integrate import dblquad
a, b = 0.05, 0.03
mu, N = 0.5, 2.0
vx, vy, w = 0.01, 0.02, 0.5
p = mu * N / (4 * a * b)
def vel(y, x):
    ux, uy = vx - w * y, vy + w * x
    s = math.sqrt(ux * ux + uy * uy)
    return ux, uy, s
fx = lambda y, x: (lambda u: -p * u[0] / u[2])(vel(y, x))
fy = lambda y, x: (lambda u: -p * u[1] / u[2])(vel(y, x))
m = lambda y, x: (lambda u: -p * (x * u[1] - y * u[0]) / u[2])(vel(y, x))
# The tol 1e-12 values are pinned in coulomb::tests::closed_form_matches_scipy_dblquad.
# Run: pip install scipy && python3 planner/benches/dblquad_reference.py
for tol in (1e-6, 1e-9, 1e-12):
    t0 = time.perf_counter()
    reps = 3
    for _ in range(reps):
        r = [dblquad(f, -a, a, -b, b, epsabs=tol * mu * N, epsrel=tol)[0] for f in (fx, fy, m)]
    dt = (time.perf_counter() - t0) / reps
    print(f"tol {tol:g}: {dt*1e3:.2f} ms per (Fx, Fy, M): {r[0]:.15e} {r[1]:.15e} {r[2]:.15e}")
