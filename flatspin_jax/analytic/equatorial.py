"""Closed forms of paper 001 (Janssens & van der Ha, equatorial torque).

A rigid body A < B < C [kg m^2] starts in a pure flat spin omega = (0, 0, Omega0)
[rad/s] about its major axis z (001 eq. 5); a constant body-fixed torque
T = (T1, T2, T3) [N m] acts from t = 0 (T3 = 0 for an *equatorial* torque). With
m_j = T_j / I_j [rad/s^2] the Euler equations read (001 eq. 4, printed with two slips,
see below)

    w1' + k1 w2 w3 = m1,    w2' - k2 w1 w3 = m2,    w3' + k3 w1 w2 = m3.

Contents, in the paper's order:

* the linear flat-spin model, w3 ~ Omega0: :func:`omega_n` (eq. 6),
  :func:`equatorial_rates` (eqs. 11-13), :func:`ellipse_centre` (eq. 14),
  :func:`ellipse_semi_axes`, :func:`ellipse_eccentricity`;
* the averaged spin: :func:`averaged_energy_rates` (eq. 16),
  :func:`spin_time_constant` (eq. 18b), :func:`averaged_spin` (eq. 18a);
* exact rates of the three energy deficits: :func:`rates_of_delta_E` (eqs. 21);
* the critical torque on x: :data:`U_STAR`, :func:`mu1_star` (eq. 24),
  :func:`T1_star_flat`;
* the first integral of an equatorial torque in the turning angle u:
  :func:`delta_E_sep_flat` (eq. 39), :func:`delta_E_sep_linear` (eq. 38b),
  :func:`u_star_equatorial` (eq. 40);
* the exact alpha-phi form of the Euler equations: :func:`omega_to_alpha_phi`,
  :func:`alpha_phi_to_omega` (eqs. 26-29), :func:`alpha_phi_vector_field`
  (eqs. 32-35, generalised to m3 != 0);
* the Fresnel model of fast recoveries: :func:`fresnel`, :func:`alpha_fresnel`
  (eq. 44), :func:`alpha_asymptotic` (eq. 45), :func:`epsilon_fresnel` (eqs. 46-47),
  :func:`delta_E_max_flat`, :func:`delta_E_max_asymptotic` (eq. 48),
  :func:`alpha_perturbation` (eq. A.7) and :func:`first_order_solution`
  (eqs. A.4-A.6).

Every function takes one state / one parameter set and is a pure JAX function: it
works under ``jax.jit``, ``jax.vmap`` and ``jax.grad``. Precision follows the inputs;
the module never touches global JAX configuration.

Slips in 001 met on the way (each rederived from the Euler equations, eq. 1):

* eq. (4a) lost its dot: w1' + k1 w2 w3 = m1 (divide eq. 1a by A);
* eq. (4c) prints k2 for k3: dividing eq. (1c) by C gives w3' + ((B - A)/C) w1 w2 = m3;
* eq. (35) says "in rho(t) and phi(t)": it means alpha(t);
* eqs. (44), (A.6), (A.7) write S(t) [S(t - t0)]: with S(x) = int_0^x sin(pi s^2/2) ds
  the substitution k_n m1 tau^2 / 2 = pi s^2 / 2 gives S(t sqrt(k_n m1 / pi)); the
  asymptotes (eqs. 45-48) are unaffected since S(inf) = 1/2;
* eq. (A.5c) prints alpha0 where eq. (35) gives alpha0^2 (also required by the units:
  w1' is rad/s^2, alpha is rad/s).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from ..physics.body import Spacecraft

__all__ = [
    "U_STAR",
    "alpha_asymptotic",
    "alpha_fresnel",
    "alpha_perturbation",
    "alpha_phi_to_omega",
    "alpha_phi_vector_field",
    "averaged_energy_rates",
    "averaged_spin",
    "delta_E_max_asymptotic",
    "delta_E_max_flat",
    "delta_E_sep_flat",
    "delta_E_sep_linear",
    "ellipse_centre",
    "ellipse_eccentricity",
    "ellipse_semi_axes",
    "epsilon_fresnel",
    "equatorial_rates",
    "first_order_solution",
    "fresnel",
    "mu1_star",
    "omega_n",
    "omega_to_alpha_phi",
    "rates_of_delta_E",
    "spin_time_constant",
    "T1_star_flat",
    "u_star_equatorial",
]


# -- helpers ------------------------------------------------------------------------------


def _torque(T: ArrayLike) -> Array:
    """T as a float (3,) array [N m]; 2 components mean T3 = 0. Shape errors at trace time."""
    t = jnp.asarray(T)
    if not jnp.issubdtype(t.dtype, jnp.floating):
        t = t.astype(jnp.result_type(float))
    if t.shape == (2,):
        t = jnp.concatenate([t, jnp.zeros((1,), t.dtype)])
    if t.shape != (3,):
        raise ValueError(
            f"torque T needs 2 or 3 components (T1, T2[, T3]) [N m], got shape {t.shape}"
        )
    return t


def _omega3(omega: ArrayLike) -> Array:
    w = jnp.asarray(omega)
    if not jnp.issubdtype(w.dtype, jnp.floating):
        w = w.astype(jnp.result_type(float))
    if w.shape != (3,):
        raise ValueError(f"rates omega need 3 components (w1, w2, w3) [rad/s], got {w.shape}")
    return w


def _k_from_inertia(inertia: Array):
    A, B, C = inertia[0], inertia[1], inertia[2]
    return (C - B) / A, (C - A) / B, (B - A) / C


def _int_sin_chirp(c, s):
    """int_0^s sin(c sigma^2 / 2) d sigma for any real c (Fresnel S, scaled; 0 for c = 0)."""
    ac = jnp.abs(c)
    safe = jnp.where(ac > 0, ac, 1.0)
    scale = jnp.sqrt(safe / jnp.pi)
    S, _ = fresnel(s * scale)
    return jnp.where(ac > 0, jnp.sign(c) * S / scale, 0.0)


def _int_cos_chirp(c, s):
    """int_0^s cos(c sigma^2 / 2) d sigma for any real c (Fresnel C, scaled; s for c = 0)."""
    ac = jnp.abs(c)
    safe = jnp.where(ac > 0, ac, 1.0)
    scale = jnp.sqrt(safe / jnp.pi)
    _, Cf = fresnel(s * scale)
    return jnp.where(ac > 0, Cf / scale, s)


# -- 2.2 the linear flat-spin model (w3 ~ Omega0) ------------------------------------------


@jax.jit
def omega_n(craft: Spacecraft, Omega0: ArrayLike) -> Array:
    """Flat-spin nutation frequency w_n = k Omega0, k = sqrt(k1 k2) [rad/s] (001 eq. 6)."""
    return craft.k_z * Omega0


@jax.jit
def equatorial_rates(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike, t: ArrayLike) -> Array:
    """Approximate equatorial rates (w1(t), w2(t)) [rad/s] from a pure flat spin (001 eqs. 11-13).

    Solution of the linearised eqs. (4a,b) with w3 frozen at Omega0 [rad/s] and
    w1(0) = w2(0) = 0: in w = w1/sqrt(k1) + j w2/sqrt(k2), w' - j w_n w = mu (eq. 9),
    w = j (mu / w_n)(1 - exp(j w_n t)) (eq. 10). Only T1, T2 [N m] enter (the model has
    m3 = 0). The relative error grows like (|m| t / Omega0)^2: w3 drifts by
    -k3 m1 m2 t^3 / 3 (eq. 7) and the omitted terms are cubic in the torque.

    Returns an array (..., 2) = (w1, w2) [rad/s] for time(s) t [s].
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    wn = omega_n(craft, Omega0)
    sk1, sk2 = jnp.sqrt(craft.k1), jnp.sqrt(craft.k2)
    mu1, mu2 = m[0] / sk1, m[1] / sk2
    phase = wn * jnp.asarray(t)
    s = jnp.sin(phase)
    one_minus_c = 2.0 * jnp.sin(0.5 * phase) ** 2  # 1 - cos without cancellation
    w1 = sk1 / wn * (mu1 * s - mu2 * one_minus_c)
    w2 = sk2 / wn * (mu1 * one_minus_c + mu2 * s)
    return jnp.stack([w1, w2], axis=-1)


@jax.jit
def ellipse_centre(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike) -> Array:
    """Centre (w1C, w2C) = (-T2/((C - A) Omega0), T1/((C - B) Omega0)) [rad/s] (001 eq. 14).

    Also the nutation-period average of (w1, w2) in the linear model (001 sec. 2.2).
    """
    T = _torque(T)
    return jnp.stack(
        [-T[1] / ((craft.C - craft.A) * Omega0), T[0] / ((craft.C - craft.B) * Omega0)]
    )


@jax.jit
def ellipse_semi_axes(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike) -> Array:
    """Semi-axes (along w1, along w2) = sqrt(k_j) |mu| / w_n [rad/s] of the eq. (13) ellipse.

    |mu|^2 = m1^2/k1 + m2^2/k2 (eq. 8). The larger one is along w2 (intermediate axis y)
    because k2 - k1 = (B - A)(A + B - C)/(AB) >= 0.
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    mod_mu = jnp.sqrt(m[0] ** 2 / craft.k1 + m[1] ** 2 / craft.k2)
    wn = omega_n(craft, Omega0)
    return jnp.stack([jnp.sqrt(craft.k1), jnp.sqrt(craft.k2)]) * mod_mu / wn


@jax.jit
def ellipse_eccentricity(craft: Spacecraft) -> Array:
    """Eccentricity sqrt(1 - k1/k2) [-] of the eq. (13) ellipse (001 sec. 2.2)."""
    return jnp.sqrt(1.0 - craft.k1 / craft.k2)


# -- 2.2 the averaged spin ------------------------------------------------------------------


@jax.jit
def averaged_energy_rates(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike) -> Array:
    """Nutation-averaged (d<E>/dt [W], (1/2) d<H^2>/dt [N^2 m^2 s^-1]) (001 eqs. 16a,b).

    Equal to k3 C m1 m2 / (k^2 Omega0) and k3 C^2 m1 m2 / (k^2 Omega0).
    """
    T = _torque(T)
    c = ellipse_centre(craft, Omega0, T)
    return jnp.stack([c[0] * T[0] + c[1] * T[1], craft.A * c[0] * T[0] + craft.B * c[1] * T[1]])


@jax.jit
def spin_time_constant(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike) -> Array:
    """tau = k^2 Omega0^3 / (3 k3 m1 m2) [s] (001 eq. 18b).

    Signed like T1 T2: tau < 0 (spin-down) in the recovering quadrant T1 > 0, T2 < 0;
    +-inf when T1 T2 = 0 (no averaged drift).
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    return craft.k_z**2 * Omega0**3 / (3.0 * craft.k3 * m[0] * m[1])


@jax.jit
def averaged_spin(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike, t: ArrayLike) -> Array:
    """Averaged spin Omega(t) = <w3> = Omega0 (1 + t/tau)^(1/3) [rad/s] (001 eq. 18a).

    Solves Omega^2 Omega' = k3 m1 m2 / k^2 (eq. 17; it follows from eq. 16b with
    H = C Omega once the slowly varying Omega replaces Omega0 in eq. 14). For tau < 0 the
    model spins down to zero at t = -tau [s]; beyond, where 1 + t/tau < 0, it returns nan.
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    # t / tau written without tau so that T1 T2 = 0 gives exactly Omega0.
    x = 1.0 + jnp.asarray(t) * 3.0 * craft.k3 * m[0] * m[1] / (craft.k_z**2 * Omega0**3)
    safe = jnp.where(x >= 0, x, 1.0)
    return jnp.where(x >= 0, Omega0 * jnp.cbrt(safe), jnp.nan)


# -- 2.3 energy deficits --------------------------------------------------------------------


@jax.jit
def rates_of_delta_E(craft: Spacecraft, omega: ArrayLike, T: ArrayLike) -> Array:
    """(d dE_max/dt, d dE_sep/dt, d dE_min/dt) [N m/s = W] at rates omega [rad/s] (001 eq. 21).

    Exact for any torque T [N m] (from eqs. 15 and 20; the gyroscopic terms conserve E
    and H^2):

        d dE_max/dt = (BC/A)(k3 m2 w2 + k2 m3 w3)
        d dE_sep/dt = (AC/B)(k1 m3 w3 - k3 m1 w1)
        d dE_min/dt = (AB/C)(k2 m1 w1 + k1 m2 w2)
    """
    w = _omega3(omega)
    T = _torque(T)
    m = craft.normalized_torque(T)
    A, B, C = craft.A, craft.B, craft.C
    k1, k2, k3 = craft.k1, craft.k2, craft.k3
    return jnp.stack(
        [
            B * C / A * (k3 * m[1] * w[1] + k2 * m[2] * w[2]),
            A * C / B * (k1 * m[2] * w[2] - k3 * m[0] * w[0]),
            A * B / C * (k2 * m[0] * w[0] + k1 * m[1] * w[1]),
        ]
    )


# -- 3.2 the critical torque on the minor axis -----------------------------------------------


def _solve_u_star() -> float:
    """Root of tan(u) (pi - 2u) = 1 on (0, pi/2): Newton, safeguarded by bisection.

    The product form (pi - 2u) sin u = cos u also vanishes at u = pi/2 (both sides
    infinite in eq. 24b), so the root is bracketed in g(u) = tan(u)(pi - 2u) - 1, which
    rises from -1 at u = 0 to +1 as u -> pi/2.
    """
    lo, hi = 0.0, 0.5 * math.pi - 1e-9
    u = 0.4
    for _ in range(100):
        g = math.tan(u) * (math.pi - 2.0 * u) - 1.0
        if g < 0:
            lo = u
        else:
            hi = u
        dg = (math.pi - 2.0 * u) / math.cos(u) ** 2 - 2.0 * math.tan(u)
        step = g / dg if dg != 0 else 0.0
        new = u - step
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        if abs(new - u) <= 4e-17 * max(1.0, abs(u)):
            u = new
            break
        u = new
    return u


#: The critical turning angle u* [rad] of 000 / 001 eq. (24b), tan(u*) = 1/(pi - 2u*):
#: u* = 0.4052351 rad = 23.2183 deg. A pure number (no inertia or spin enters), so its
#: derivative with respect to every parameter is exactly zero and derivatives of
#: :func:`mu1_star` flow only through the inertia coefficients.
U_STAR: float = _solve_u_star()


@jax.jit
def mu1_star(craft: Spacecraft) -> Array:
    """Critical normalised torque mu1* = (k1/2) sqrt(k2/k3) sin(2u*) [-] (001 eq. 24a).

    mu1 = m1 / Omega0^2; a torque T1 alone on x recovers a pure flat spin within the first
    nutation revolution iff mu1 > mu1*.
    """
    return 0.5 * craft.k1 * jnp.sqrt(craft.k2 / craft.k3) * math.sin(2.0 * U_STAR)


@jax.jit
def T1_star_flat(craft: Spacecraft, Omega0: ArrayLike) -> Array:
    """Critical torque T1* = A mu1* Omega0^2 [N m] for a pure flat spin at Omega0 [rad/s].

    16.2202 N m for A, B, C = 200, 300, 400 kg m^2 at 5 rpm (001 quotes 16.2203,
    000 eqs. 26-27 give 16.22).
    """
    return craft.A * mu1_star(craft) * jnp.asarray(Omega0) ** 2


# -- 5.3 the first integral in the turning angle u -------------------------------------------


@jax.jit
def delta_E_sep_flat(craft: Spacecraft, Omega0: ArrayLike) -> Array:
    """dE_sep(0) = (AC/2B) k1 Omega0^2 [N m] of a pure flat spin at Omega0 [rad/s] (001 eq. 39)."""
    return craft.A * craft.C / (2.0 * craft.B) * craft.k1 * jnp.asarray(Omega0) ** 2


@jax.jit
def delta_E_sep_linear(craft: Spacecraft, Omega0: ArrayLike, T1: ArrayLike, u: ArrayLike) -> Array:
    """dE_sep(u) = dE_sep(0) - (AC/B) k3 m1 u [N m] (001 eqs. 38b, 39).

    u = int_0^t w1 dt [rad] is the turning angle about x. Exact for any torque with
    T3 = 0 (eq. 22b does not involve T2), starting from a pure flat spin at Omega0
    [rad/s]; T1 [N m].
    """
    m1 = jnp.asarray(T1) / craft.A
    return delta_E_sep_flat(craft, Omega0) - craft.A * craft.C / craft.B * craft.k3 * m1 * u


@jax.jit
def u_star_equatorial(craft: Spacecraft, Omega0: ArrayLike, T1: ArrayLike) -> Array:
    """Turning angle about x at the separatrix crossing u* = Omega0^2 k1 / (2 m1 k3) [rad].

    001 eq. (40): the zero of eq. (38b). Exact for any T2 when T3 = 0; T1 [N m] > 0,
    Omega0 [rad/s].
    """
    m1 = jnp.asarray(T1) / craft.A
    return jnp.asarray(Omega0) ** 2 * craft.k1 / (2.0 * m1 * craft.k3)


# -- 5.2 the alpha-phi system ---------------------------------------------------------------


@jax.jit
def omega_to_alpha_phi(craft: Spacecraft, omega: ArrayLike) -> Array:
    """Rates omega [rad/s] -> state (alpha [rad/s], phi [rad], w1 [rad/s]) (001 eqs. 26-29).

    alpha = sqrt(2A dE_max/(BC)) = sqrt(k3 w2^2 + k2 w3^2) (eq. 29), and
    w2 = a sin(phi), w3 = b cos(phi) with a = alpha/sqrt(k3), b = alpha/sqrt(k2)
    (eqs. 26-27), so phi = atan2(sqrt(k3) w2, sqrt(k2) w3) in (-pi, pi]. Singular
    (phi undefined) for a pure spin about x, alpha = 0.
    """
    w = _omega3(omega)
    y = jnp.sqrt(craft.k3) * w[1]
    x = jnp.sqrt(craft.k2) * w[2]
    return jnp.stack([jnp.sqrt(x**2 + y**2), jnp.arctan2(y, x), w[0]])


@jax.jit
def alpha_phi_to_omega(craft: Spacecraft, state: ArrayLike) -> Array:
    """State (alpha [rad/s], phi [rad], w1 [rad/s]) -> rates (w1, w2, w3) [rad/s] (001 eq. 26)."""
    s = jnp.asarray(state)
    alpha, phi, w1 = s[0], s[1], s[2]
    return jnp.stack(
        [w1, alpha / jnp.sqrt(craft.k3) * jnp.sin(phi), alpha / jnp.sqrt(craft.k2) * jnp.cos(phi)]
    )


def alpha_phi_vector_field(t, y, args) -> Array:
    """The Euler equations in (alpha, phi, w1) (001 eqs. 32-35), diffrax signature f(t, y, args).

    y = (alpha [rad/s], phi [rad], w1 [rad/s]); args = (inertia (A, B, C) [kg m^2],
    torque (T1, T2, T3) [N m]). Exact (no averaging). With X = sqrt(k2) w3 = alpha cos phi,
    Y = sqrt(k3) w2 = alpha sin phi and eqs. (4b,c):

        alpha' = m2 sqrt(k3) sin(phi) + m3 sqrt(k2) cos(phi)               (32 + m3)
        phi'   = k_n w1 + (m2 sqrt(k3) cos(phi) - m3 sqrt(k2) sin(phi))/alpha   (33 + m3)
        w1'    = m1 - k1/(2 k_n) alpha^2 sin(2 phi)                         (35)

    with k_n = sqrt(k2 k3) (eq. 34). The m3 terms are the generalisation the paper
    mentions after eq. (35). Singular at alpha = 0 (pure spin about x).
    """
    inertia, torque = args
    inertia = jnp.asarray(inertia)
    torque = jnp.asarray(torque)
    k1, k2, k3 = _k_from_inertia(inertia)
    m = torque / inertia
    kn = jnp.sqrt(k2 * k3)
    sk2, sk3 = jnp.sqrt(k2), jnp.sqrt(k3)
    alpha, phi, w1 = y[0], y[1], y[2]
    s, c = jnp.sin(phi), jnp.cos(phi)
    return jnp.stack(
        [
            m[1] * sk3 * s + m[2] * sk2 * c,
            kn * w1 + (m[1] * sk3 * c - m[2] * sk2 * s) / alpha,
            m[0] - k1 / (2.0 * kn) * alpha**2 * jnp.sin(2.0 * phi),
        ]
    )


# -- Fresnel integrals ----------------------------------------------------------------------

# Cephes `fresnl` (S. L. Moshier) rational approximations; the same as scipy.special.fresnel.
_SN = (
    -2.99181919401019853726e3,
    7.08840045257738576863e5,
    -6.29741486205862506537e7,
    2.54890880573376359104e9,
    -4.42979518059697779103e10,
    3.18016297876567817986e11,
)
_SD = (  # leading 1.0 implied
    2.81376268889994315696e2,
    4.55847810806532581675e4,
    5.17343888770096400730e6,
    4.19320245898111231129e8,
    2.24411795645340920940e10,
    6.07366389490084639049e11,
)
_CN = (
    -4.98843114573573548651e-8,
    9.50428062829859605134e-6,
    -6.45191435683965050962e-4,
    1.88843319396703850064e-2,
    -2.05525900955013891793e-1,
    9.99999999999999998822e-1,
)
_CD = (
    3.99982968972495980367e-12,
    9.15439215774657478799e-10,
    1.25001862479598821474e-7,
    1.22262789024179030997e-5,
    8.68029542941784300606e-4,
    4.12142090722199792936e-2,
    1.00000000000000000118e0,
)
_FN = (
    4.21543555043677546506e-1,
    1.43407919780758885261e-1,
    1.15220955073585758835e-2,
    3.45017939782574027900e-4,
    4.63613749287867322088e-6,
    3.05568983790257605827e-8,
    1.02304514164907233465e-10,
    1.72010743268161828879e-13,
    1.34283276233062758925e-16,
    3.76329711269987889006e-20,
)
_FD = (  # leading 1.0 implied
    7.51586398353378947175e-1,
    1.16888925859191382142e-1,
    6.44051526508858611005e-3,
    1.55934409164153020873e-4,
    1.84627567348930545870e-6,
    1.12699224763999035261e-8,
    3.60140029589371370404e-11,
    5.88754533621578410010e-14,
    4.52001434074129701496e-17,
    1.25443237090011264384e-20,
)
_GN = (
    5.04442073643383265887e-1,
    1.97102833525523411709e-1,
    1.87648584092575249293e-2,
    6.84079380915393090172e-4,
    1.15138826111884280931e-5,
    9.82852443688422223854e-8,
    4.45344415861750144738e-10,
    1.08268041139020870318e-12,
    1.37555460633261799868e-15,
    8.36354435630677421531e-19,
    1.86958710162783235106e-22,
)
_GD = (  # leading 1.0 implied
    1.47495759925128324529e0,
    3.37748989120019970451e-1,
    2.53603741420338795122e-2,
    8.14679107184306179049e-4,
    1.27545075667729118702e-5,
    1.04314589657571990585e-7,
    4.60680728146520428211e-10,
    1.10273215066240270757e-12,
    1.38796531259578871258e-15,
    8.39158816283118707363e-19,
    1.86958710162783236342e-22,
)


def _polevl(x, coef):
    ans = jnp.full_like(x, coef[0])
    for c in coef[1:]:
        ans = ans * x + c
    return ans


def _p1evl(x, coef):
    ans = x + coef[0]
    for c in coef[1:]:
        ans = ans * x + c
    return ans


def _sincos_half_pi_sq(x):
    """(sin, cos) of pi x^2 / 2 with the argument reduced mod 2 pi before rounding grows.

    With x = n + f (n integer, |f| <= 1/2): x^2 = n^2 + 2nf + f^2 and n^2 = n mod 2
    (mod 4), so the reduced argument keeps an absolute error ~ eps |x| instead of
    eps x^2 (which would cost all digits of the oscillating terms by x ~ 1e8).
    """
    n = jnp.round(x)
    f = x - n
    r = jnp.mod(n, 2.0) + jnp.mod(2.0 * n * f, 4.0) + f * f
    arg = (0.5 * jnp.pi) * r
    return jnp.sin(arg), jnp.cos(arg)


def _fresnel_impl(x):
    ax = jnp.abs(x)
    x2 = ax * ax
    small = x2 < 2.5625
    # Power series branch (|x| < 1.6), on a safe argument elsewhere.
    xs = jnp.where(small, ax, 0.0)
    xs2 = xs * xs
    t4 = xs2 * xs2
    ss = xs * xs2 * _polevl(t4, _SN) / _p1evl(t4, _SD)
    cc = xs * _polevl(t4, _CN) / _polevl(t4, _CD)
    # Asymptotic auxiliary functions f, g (|x| >= 1.6). Cephes returns 1/2 beyond
    # |x| = 36974, an absolute error up to 1/(pi x) ~ 9e-6; the expansion is kept for all x.
    finite = jnp.isfinite(ax)
    xl = jnp.where(small | ~finite, 2.0, ax)
    tl = jnp.pi * xl * xl
    u = 1.0 / (tl * tl)
    f = 1.0 - u * _polevl(u, _FN) / _p1evl(u, _FD)
    g = (1.0 / tl) * _polevl(u, _GN) / _p1evl(u, _GD)
    s, c = _sincos_half_pi_sq(xl)
    px = jnp.pi * xl
    cl = 0.5 + (f * s - g * c) / px
    sl = 0.5 - (f * c + g * s) / px
    cl = jnp.where(finite, cl, 0.5)
    sl = jnp.where(finite, sl, 0.5)
    S = jnp.where(small, ss, sl)
    C = jnp.where(small, cc, cl)
    sign = jnp.where(x < 0, -1.0, 1.0).astype(S.dtype)
    return sign * S, sign * C


@jax.custom_jvp
def _fresnel(x):
    return _fresnel_impl(x)


@_fresnel.defjvp
def _fresnel_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    S, C = _fresnel(x)
    s, c = _sincos_half_pi_sq(x)
    return (S, C), (s * dx, c * dx)


@jax.jit
def fresnel(x: ArrayLike) -> tuple[Array, Array]:
    """Fresnel integrals (S(x), C(x)), S = int_0^x sin(pi t^2/2) dt, C with cos [-].

    The normalisation of scipy.special.fresnel and of 001 eq. (44) (Gradshteyn-Ryzhik).
    Cephes rational approximations for |x| < 1.6, the Cephes asymptotic auxiliary functions
    beyond, with pi x^2/2 reduced mod 2 pi exactly; odd in x; S, C -> +-1/2 as x -> +-inf.
    Absolute error ~1e-15 in float64 for all real x. Derivatives (custom JVP) are the
    integrands sin(pi x^2/2), cos(pi x^2/2). Elementwise on arrays.
    """
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return _fresnel(x)


# -- 5.4 the Fresnel model of fast recoveries ------------------------------------------------


@jax.jit
def delta_E_max_flat(craft: Spacecraft, Omega0: ArrayLike) -> Array:
    """dE_max(0) = (BC/2A) k2 Omega0^2 [N m] of a pure flat spin at Omega0 [rad/s] (001 eq. 20a).

    54.831 N m for the paper craft at 5 rpm (001 Table 1).
    """
    return craft.B * craft.C / (2.0 * craft.A) * craft.k2 * jnp.asarray(Omega0) ** 2


@jax.jit
def alpha_fresnel(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike, t: ArrayLike) -> Array:
    """Averaged alpha(t) = Omega0 sqrt(k2) + m2 sqrt(k3) sqrt(pi/(k_n m1)) S(t sqrt(k_n m1/pi)).

    001 eqs. (41)-(44) [rad/s]: eq. (32) integrated along the averaged phase
    phi = k_n m1 t^2 / 2 (eq. 42) from a pure flat spin at Omega0 [rad/s]; T [N m]
    (T3 unused), t [s]. The paper prints S(t); the Fresnel argument must be scaled (see the
    module notes). Evaluates eq. (43) for either sign of T1 (T1 = 0: alpha = alpha0); the
    model is meant for T1 > 0 in the fast-recovery zone.
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    c = craft.k_n * m[0]
    return Omega0 * jnp.sqrt(craft.k2) + m[1] * jnp.sqrt(craft.k3) * _int_sin_chirp(
        c, jnp.asarray(t)
    )


@jax.jit
def alpha_asymptotic(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike) -> Array:
    """alpha(inf) = Omega0 sqrt(k2) {1 + (m2/(2 Omega0)) sqrt(k3/k2) sqrt(pi/(k_n m1))} [rad/s].

    001 eq. (45), the t -> inf limit of eq. (44) (S(inf) = 1/2). nan unless T1 > 0.
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    m1 = jnp.where(m[0] > 0, m[0], 1.0)
    ratio = m[1] / (2.0 * Omega0) * jnp.sqrt(craft.k3 / craft.k2)
    val = Omega0 * jnp.sqrt(craft.k2) * (1.0 + ratio * jnp.sqrt(jnp.pi / (craft.k_n * m1)))
    return jnp.where(m[0] > 0, val, jnp.nan)


@jax.jit
def epsilon_fresnel(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike) -> Array:
    """epsilon = (sqrt(pi)/2)(sqrt(k_n)/k2) mu2/sqrt(mu1) [-], mu_j = m_j/Omega0^2 (001 eqs. 46-47).

    alpha(inf)/alpha0 = 1 + epsilon (eq. 46a). Omega0 [rad/s], T [N m]; nan unless T1 > 0.
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    mu = m / jnp.asarray(Omega0) ** 2
    mu1 = jnp.where(mu[0] > 0, mu[0], 1.0)
    val = 0.5 * jnp.sqrt(jnp.pi) * jnp.sqrt(craft.k_n) / craft.k2 * mu[1] / jnp.sqrt(mu1)
    return jnp.where(mu[0] > 0, val, jnp.nan)


@jax.jit
def delta_E_max_asymptotic(craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike) -> Array:
    """dE_max(inf) = dE_max(0) (1 + epsilon)^2 [N m] of the Fresnel model (001 eq. 48).

    dE_max(0) = (BC/2A) k2 Omega0^2 (:func:`delta_E_max_flat`). Valid only deep in the
    fast-recovery zone (001 sec. 5.4-5.5); nan unless T1 > 0.
    """
    eps = epsilon_fresnel(craft, Omega0, T)
    return delta_E_max_flat(craft, Omega0) * (1.0 + eps) ** 2


@jax.jit
def alpha_perturbation(
    craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike, t: ArrayLike, t0: ArrayLike
) -> Array:
    """alpha(t) ~ Omega0 sqrt(k2) + m2 sqrt(k3) sqrt(pi/(k_n m1)) S((t - t0) sqrt(k_n m1/pi)).

    001 eq. (A.7) [rad/s]: the first-order solution about the secular line
    w1 = m1 (t - t0) that starts at t0 [s] (t >= t0). Equals :func:`alpha_fresnel` at t - t0.
    """
    return alpha_fresnel(craft, Omega0, T, jnp.asarray(t) - t0)


@jax.jit
def first_order_solution(
    craft: Spacecraft, Omega0: ArrayLike, T: ArrayLike, t: ArrayLike, t0: ArrayLike
) -> Array:
    """First-order (alpha [rad/s], phi [rad], w1 [rad/s]) about the secular line (001 App. A).

    Secular parts (eqs. A.4): alpha0 = Omega0 sqrt(k2), w1 = m1 s, phi0 = k_n m1 s^2/2 with
    s = t - t0 [s] (t >= t0). Periodic corrections, eqs. (A.5) integrated in Fresnel form:

        d_alpha = m2 sqrt(k3) int_0^s sin(k_n m1 sigma^2/2)                 (A.6)
        d_phi   = (m2 sqrt(k3)/alpha0) int_0^s cos(k_n m1 sigma^2/2)       (A.5b)
        d_1     = -(k1 alpha0^2/(2 k_n)) int_0^s sin(k_n m1 sigma^2)        (A.5c)

    (A.5c) as printed has alpha0, eq. (35) gives alpha0^2. As in the paper, the
    corrections do not feed back (no k_n d_1 term in d_phi). Returns an array (..., 3).
    """
    T = _torque(T)
    m = craft.normalized_torque(T)
    k1, kn = craft.k1, craft.k_n
    s = jnp.asarray(t) - t0
    c = kn * m[0]
    alpha0 = Omega0 * jnp.sqrt(craft.k2)
    d_alpha = m[1] * jnp.sqrt(craft.k3) * _int_sin_chirp(c, s)
    d_phi = m[1] * jnp.sqrt(craft.k3) / alpha0 * _int_cos_chirp(c, s)
    d_1 = -k1 * alpha0**2 / (2.0 * kn) * _int_sin_chirp(2.0 * c, s)
    return jnp.stack([alpha0 + d_alpha, 0.5 * c * s**2 + d_phi, m[0] * s + d_1], axis=-1)
