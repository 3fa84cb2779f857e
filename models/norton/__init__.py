"""The Norton port: a slow provider (step H) seen by a fast consumer (step h = H / m).

Written by hand: this is the project's coupling scheme (docs/design.md, "The Norton port"). The port joins n DOFs of
the provider (selected by L) to n DOFs of the consumer. lambda is the force the consumer exerts on the
provider at the port; the provider exerts -lambda on the consumer.

Dynamic mode, two schemes. Both offer the consumer the provider as a damper Z = (gamma H L M~^-1 L^T)^-1
(N s/m) plus an equivalent force f_eq(theta), theta = (t - t_n) / H, over each coarse interval [t_n, t_n + H];
Z sits in the consumer's damping matrix (implicit, factored once). They differ in what crosses back.

"mean" (the region port's, MeanProvider and MeanConsumer; docs/design.md, "The mean-force scheme"): the provider's
average-acceleration step is the trapezoidal rule, in which a load enters only through its mean over the
step, and its mean port velocity is affine in that mean: V = v_free + Z^-1 (Lambda - Lambda_held). So:

- provider: a free step with the last mean port force Lambda_held, mean free port velocity v_free (its port
  displacement change over H); F = Lambda_held - Z v_free; offers f_eq0 = F - s / 2, f_eq1 = F + s / 2
  with s = F - F_prev, the change since the interval before (zero after a reset);
- consumer: f_eq(theta) starts where the last interval's ended (the load its acceleration already holds),
  follows the line from f_eq0 to f_eq1 and has a bubble 6 theta (1 - theta) b that makes its mean over the
  consumer's steps exactly F; it returns Lambda = F + Z (u_port(t_n + H) - u_port(t_n)) / H, the mean of
  its port force over the interval;
- provider: corrects its free state so that its step's mean port load is Lambda. Its port displacement
  change is then H Z^-1 (Lambda - F) = the consumer's: the two sides' port displacements agree at every
  coarse point, with no drift to correct.

The port's energy balance over an interval is exactly -sum h |v_j - V|_Z^2 - sum h v_j . df_j (v_j the
consumer's step-mean port velocities, V their mean, df_j the profile's step means less F): dissipative
but for the last term, which the profile's shape makes and which is at most sum h |df_j|_{Z^-1}^2 / 4. The
consumer keeps the energy the port has dissipated so far (its reserve, at most ENERGY_CAP of its own
energy) and scales the profile's shape by the largest rho in [0, 1] whose worst case fits the reserve.
When none does (the bubble alone would not), the interval starts from a jump: the consumer sets its
acceleration to hold the line's start (one solve with its mass factor, no work done) and scales the line
alone to the reserve, down to a constant F. The coupled energy therefore never rises above an earlier
value by more than the reserve. (The identity is the trapezoidal rule's: exact for an average-
acceleration consumer; for one with a little numerical dissipation, as the fine unit's, the reserve is
still measured with it, and the guarantee is not proven.)

The region port's spring (docs/design.md, "The port's spring"): the provider also offers S = (L K*^-1 L^T)^-1,
its static stiffness at the port. The consumer then sees it as the spring S on its port displacement beside
the damper Z - H S / 2 (positive semidefinite: 2 Z / H is the Schur complement of K + 2 C / H + 4 M / H^2),
with the rest g = F - S u_port(t_n) as the profile's mean, and returns L = F + Z (u_port(t_n + H) -
u_port(t_n)) / H: the mean of what it felt plus the spring's end-point mean less its exact mean, which is
what the provider's trapezoid pairs with its end states. The damper alone hands back the exact mean, and the
provider's quasi-static response then comes out wrong by about H^2 lambda'' / 12 (an error in phase with a
slow press, 1.4-5 times the monolithic body's at H for m >= 5-20). The profile's line has the rest's change
since the interval before as its slope (docs/design.md, "The rest's trend"), not F's: F's change holds the
spring's, which the spring already follows. The energy identity holds with Z - H S / 2 in place of Z (both
sides count the spring's work alike), and so does the reserve, which pays for that line as for F's.

"end" (the tool port's, EndProvider, whose consumer is the haptic device; on the region port the earlier
scheme, kept for comparison in reference/schemes.py; a Gravouil-Combescure-type coupling):

- provider: a free Newmark step with lambda_n held, giving v_free, and offers f_eq0 = lambda_n - Z v(t_n),
  f_eq1 = lambda_n - Z v_free; f_eq linear between them;
- consumer: at t_n + H returns lambda = f_eq1 + Z v_port;
- provider: corrects its free state by M~^-1 L^T (lambda - lambda_n), which is exactly the step it would
  have taken under lambda, so the port velocities agree at every coarse point.

Velocity continuity at coarse points leaves the port displacements of the two sides free to creep apart,
and the interface can make energy at large m (undamped, 2-3x after a pulse at m = 50-100;
results/benchmarks/coupling_large_m.md). The consumer closes the gap: knowing the provider's port
displacement u_P(t_n) (the port's ``u`` output), it adds to f_eq the bias g Z (u_c - u_P) / H, a velocity
target that closes the gap in about H / g. The bias reaches the provider through lambda, so action equals
reaction. The bias is an explicit spring between the two sides, so the gain is bounded: g = 1 made the
undamped paper body grow after about 3000 intervals at m = 3, while g = 0.3 and 0.5 stayed bounded over
10^4 intervals for m = 2..20 (tests/benchmarks/bench_coupling.py); reference.schemes.DRIFT_GAIN = 0.3 keeps a margin.

Static comparison modes (Astley & Hayward 1998, and its exact version; reference/schemes.py): the provider is quasi-static
and offers a static stiffness S instead of Z: one value per port DOF, S_ii = F_i / u_i with the rest of
the parent free (the paper's), or the full Schur complement (L K*^-1 L^T)^-1. Over each interval it
solves K* u = L^T lambda_n and offers the constant f_eq = lambda_n - S u_port; the consumer feels a
spring S plus -f_eq and returns lambda = f_eq + S u_port. With the full Schur complement f_eq is zero
and the consumer sees the exact static condensation of the parent.

The package: the shared parts (parts.py), the provider's side with its pipelining data (provider.py), the
consumer's side (consumer.py), one class per scheme. The comparison variants (the "end" consumer, the static
modes, the flat rest, the provider without its spring) and the two-level harness live in reference/, which
the FMUs do not carry.
"""

from models.norton.consumer import ConsumerPort, IntervalState, MeanConsumer
from models.norton.parts import ENERGY_CAP, check_port, port_damper, spring_from_flexibility
from models.norton.provider import EndProvider, MeanProvider, Pipeline, ProviderPort

__all__ = ["ConsumerPort", "ENERGY_CAP", "EndProvider", "IntervalState", "MeanConsumer", "MeanProvider", "Pipeline",
           "ProviderPort", "check_port", "port_damper", "spring_from_flexibility"]
