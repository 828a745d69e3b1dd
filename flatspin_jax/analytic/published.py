"""Every number the two seed papers print that the code or the tests compare with, once.

Plain data, typed from the papers' text: each value is the string *as printed*, so that its
precision travels with it (half a unit of the last printed digit, see
:func:`flatspin_jax.reproduce.common.printed_tolerance`). Nothing here is computed. Where
a printed number is known to be wrong, the value stays as printed and ERRATA.md (at the
repository root) says what is right; the tests that pin the corrected value cite its tag.

Papers:

* 000 - Janssens & van der Ha 2014, "Analytical Solution for Flat-Spin Recovery of
  Spinning Satellites" (torque on the minor axis x). It has no numbered sections; places
  are named by its section titles ("Results for Flat-Spin Recovery", "Results of
  Simulations", "Numerical Analysis", "Approximate Analytical Model", Appendix A).
* 001 - Janssens & van der Ha, "Dynamical Modeling for Flat-Spin Recovery Applications"
  (equatorial torque T1 > 0, any T2; zones of motion; Tables 1-2).

Units: rates rad/s, angles deg, torques N m, energies N m, times s, unless a key says rpm.
"""

from __future__ import annotations

__all__ = [
    "CRAFT_000", "CRAFT_001",
    "TABLE1_000_COLUMNS", "TABLE1_000", "TABLE1_000_H0", "TABLE1_000_LEVELS", "EQ24_000",
    "TEXT_000",
    "TABLE1_001_EVENTS", "TABLE1_001", "TABLE2_001", "TABLE2_001_MAGNITUDE",
    "TABLE2_001_APPROXIMATE", "TEXT_001",
    "MEAN_ABS_DIFF_001",
]

# -- the papers' spacecraft, in their own words -------------------------------------------

#: 000 eq. (23) and the paragraph after it: A, B, C [kg m^2] and the flat-spin rate
#: omega30 = 5 rpm about the major axis z ("a 10 [rpm] spin about the minor inertia axis
#: (x) prior to the flat-spin"), omega10 = omega20 = 0.
CRAFT_000 = {"A": "200", "B": "300", "C": "400", "omega30_rpm": "5"}
#: 001 sec. 3.3 ("The Figures presented in this paper originate from dynamical simulations
#: that employ the following moments of inertia: A = 200, B = 300, C = 400 kg m^2") and the
#: caption of Fig. 3 ("omega30 = 5 rpm").
CRAFT_001 = {"A": "200", "B": "300", "C": "400", "omega30_rpm": "5"}

# -- 000 ------------------------------------------------------------------------------------

#: Column keys of 000 Table 1 ("Summary of Inputs and Results of Simulations"):
#: omega10, omega20, omega30 [rad/s], u0 [deg], Omega_c^2(t1*) [rad^2/s^2, printed
#: "rad/s^2", ERRATA E-000-units], T1* [N m], u(omega1 = 0) = u* [deg].
TABLE1_000_COLUMNS = ("w10", "w20", "w30", "u0", "Oc2", "T1*", "u*")
#: 000 Table 1, row by row, as printed (section "Results of Simulations"). Rows 1C/1D and
#: 2C/2D: ERRATA E-000-T1-w10, E-000-T1-CD.
TABLE1_000 = {
    "flat": ("0", "0", "0.5236", "90", "0.05832", "16.22", "23.22"),
    "1A": ("0", "0.2388", "0.4920", "73.45", "0.06253", "18.98", "30.95"),
    "1B": ("0", "-0.2388", "0.4920", "106.55", "0.05032", "11.47", "16.12"),
    "1C": ("0.2070", "0", "0.5133", "90", "0.05385", "14.12", "20.53"),
    "1D": ("-0.2070", "0", "0.5133", "90", "0.05385", "14.12", "20.53"),
    "2A": ("0", "0.6046", "0.2618", "35.26", "0.05120", "15.83", "35.26"),
    "2B": ("0", "-0.6046", "0.2618", "144.74", "0.03458", "2.245", "3.843"),
    "2C": ("0.5236", "0", "0.4534", "90", "0.03516", "3.701", "6.367"),
    "2D": ("-0.5236", "0", "0.4534", "90", "0.03516", "3.701", "6.367"),
}
#: 000 Table 1, head of the left column: H0 [N m s].
TABLE1_000_H0 = "209.44"
#: 000 Table 1, left column: nu_MAX [deg] -> (E0, dE) [N m] of rows 1A-1D and 2A-2D.
TABLE1_000_LEVELS = {20.0: ("56.969", "52.693"), 60.0: ("68.539", "41.123")}
#: 000 eq. (24), the flat spin's auxiliary parameters: H0 [N m s], E0, dE [N m],
#: Omega_c^2 [rad^2/s^2].
EQ24_000 = {"H0": "209.44", "E0": "54.831", "dE": "54.831", "Oc2": "0.058324"}

#: 000 numbers in the text, by what they are (where they are printed in the comment).
TEXT_000 = {
    # "Results for Flat-Spin Recovery", after eq. (27): u* and T1* of the flat spin.
    "u_star": "23.22",
    "T1_star": "16.22",
    # same section, Fig. 4: the dashed curve "for T1 = 13 [Nm]" (no recovery) and the
    # purple curve "for T1 = 25 [Nm]" (no extrema).
    "T1_fig4_no_recovery": "13",
    "T1_fig4_no_extrema": "25",
    # same section, on Fig. 5: "The maximum possible critical torque value is
    # T1* = 22.38 [Nm] ... horizontal tangent at u* = 45 deg".
    "T1_max": "22.38",
    "u_T1_max": "45",
    # same section, after eq. (28b) and on Fig. 6: u_sep, and u* rounded ("u = 23.2 deg").
    "u_sep": "10.93",
    "u_star_fig6": "23.2",
    # "Results of Simulations", after Table 1: "14.13 versus 16.22" (1C/1D against the
    # flat spin; ERRATA E-000-text-14.13) and "3.7 versus 15.8 Nm" (2C/2D against 2A;
    # ERRATA E-000-text-15.8).
    "T1_1C_text": "14.13",
    "T1_flat_text": "16.22",
    "T1_2C_text": "3.7",
    "T1_2A_text": "15.8",
    # same place, Figs. 8: case 1D "u increases at first until u_max = 96.11 deg"
    # (ERRATA E-000-uD).
    "u_max_1D": "96.11",
    # "Numerical Analysis", on Fig. 12: omega1 "reaches a local maximum after about 5.6 [s]".
    "t_w1_max": "5.6",
    # same section, on Figs. 13: "T1 is (marginally) too weak for a recovery, i.e.
    # T1 = 16.22".
    "T1_weak": "16.22",
    # "Approximate Analytical Model", before eq. (35) and on Fig. 11: "t_u=0 = 55.66 [s]"
    # (ERRATA E-000-F11).
    "t_u0": "55.66",
    # same section, before eq. (39): "nu_u0 = 70.68 deg" (ERRATA E-000-39).
    "nu_u0": "70.68",
    # same section, on Fig. 14b: the difference "increases gradually at an average rate
    # of 0.02 [rad] per second" over 60-140 s (ERRATA E-000-F14).
    "u_approx_rate": "0.02",
    # Appendix A, on Fig. A.1: I_ref in {A, C} lies "in-between the curves
    # I_nor = A/C = 0.5 and I_nor = 1".
    "I_nor_A_over_C": "0.5",
    "I_nor_C": "1",
}

# -- 001 ------------------------------------------------------------------------------------

#: Rows of 001 Table 1 with an event time and omega1 there: key of
#: :class:`flatspin_jax.recovery.events.RecoveryMetrics`, the row's label.
TABLE1_001_EVENTS = (("t_first_min_w1", "1st minimum of w1"), ("t_sep", "dE_sep = 0"),
                     ("t_w3_zero", "w3 = 0"), ("t_w2_zero", "w2 = 0"))
#: 001 Table 1 ("Comparison of Results for Torque Strategies of Figs. 7a,b"), one column
#: per torque: T = (T1, T2) [N m] (the column heads "T = {T*, 0}" with T* = 16.2203 N m of
#: sec. 4, and "T = {10,-10}"), the times [s] and omega1 [rad/s] of the events of
#: :data:`TABLE1_001_EVENTS` (None: printed "≈0"; the (10, -10) column prints its first
#: omega1 as "≈ 0.022"), t_s [s] ("Linear omega1(t_s) = 0") and dE_max initial, final [N m].
TABLE1_001 = {
    "T*": dict(T=("16.2203", "0"), times=("32.874", "53.188", "55.527", "61.291"),
               w1=(None, "0.140", "0.275", "1.117"), t_s="49.136",
               dE=("54.831", "54.831")),
    "10,-10": dict(T=("10", "-10"), times=("20.133", "35.6", "43.242", "47.317"),
                   w1=("0.022", "0.333", "0.576", "0.794"), t_s="31.365",
                   dE=("54.831", "4.875")),
}
#: 001 Table 2 ("Results for Varying Angle alpha and Torque Magnitude 16 Nm"): -alpha [deg]
#: -> (T1, T2) [N m], t(omega1,min), t_sep, t(omega3 = 0) [s], dE_max(inf) [N m]. Row 70
#: prints its torque as "5.4715.03" (a lost separator, ERRATA E-001-T2-70); rows 55, 31.08,
#: 50, 65: ERRATA E-001-T2-55, -31, -50, -65; the dE_max(inf) column: E-001-T2-dE.
TABLE2_001 = {
    31.08: (("13.71", "-8.25"), "14.85", "17.55", "21.41", "18"),
    40.0: (("12.26", "-10.28"), "16.61", "20.86", "25.71", "8"),
    45.0: (("11.31", "-11.31"), "17.96", "24.28", "30.79", "3.5"),
    50.0: (("10.28", "-12.25"), "19.14", "28.66", "39.56", "1.17"),
    50.5: (("10.18", "-12.35"), "19.23", "29.10", "40.42", "1.135"),
    51.0: (("10.07", "-12.43"), "19.31", "29.52", "41.06", "1.14"),
    55.0: (("9.18", "-13.01"), "19.75", "32.81", "43.03", "2"),
    60.0: (("8", "-13.86"), "19.75", "35.63", "45.60", "3.25"),
    65.0: (("6.76", "-14.5"), "19.65", "39.91", "53", "2.2"),
    70.0: (("5.47", "-15.03"), "19.56", "50.87", "180", "0.11"),
}
#: 001 Table 2, its title: the torque magnitude |T| [N m] of every row.
TABLE2_001_MAGNITUDE = "16"
#: Rows of 001 Table 2 whose dE_max(inf) is printed with a "~" ("~18", "~8").
TABLE2_001_APPROXIMATE = frozenset({31.08, 40.0})

#: 001 numbers in the text and captions, by what they are (where in the comment).
TEXT_001 = {
    # sec. 4: "T* = 16.2203 Nm (red dot in Fig. 6)" (ERRATA E-001-T1-Tstar) and the green
    # dot T = [10, -10] "with modulus |T| = 14.14 Nm".
    "T_star": "16.2203",
    "green_T": ("10", "-10"),
    "green_norm": "14.14",
    # sec. 3.2: "an unstable stationary solution (u* ≈ 23.2 deg, Fig. 6 of Ref. 2)".
    "u_star": "23.2",
    # sec. 4 on Fig. 8: "The asymptotic value is reached for the first time at 51.34 s"
    # (ERRATA E-001-F8).
    "t_first_asymptote": "51.34",
    # sec. 4 on Table 2: "At -alpha = 50.5 deg the asymptotic value of dE_max reaches its
    # minimum" (ERRATA E-001-T2-dE); "When -alpha increases further to about 65 deg ...
    # the 'Slow Recovery' zone".
    "alpha_min_dE": "50.5",
    "alpha_slow_zone": "65",
    # caption of Figs. 1: "T1 = 16.22 Nm; a) T2 = 10; b) T2 = -10 Nm".
    "fig1_T1": "16.22",
    "fig1a_T2": "10",
    "fig1b_T2": "-10",
    # caption of Fig. 3: "T1 = 10; T2 = 100 Nm; omega30 = 5 rpm".
    "fig3_T": ("10", "100"),
    "fig3_w30_rpm": "5",
    # sec. 3.4 on Figs. 4: "the first positive minimum of omega1 occurs (t ≈ 95 s, Fig. 4a)",
    # "the crossings of omega3 = 0 occur at t ≈ 105 s in Fig 4a and much later, i.e. at
    # t > 300 s, in Fig. 4b".
    "fig4a_t_first_pos_min_w1": "95",
    "fig4a_t_w3_zero": "105",
    "fig4b_t_w3_zero_after": "300",
    # sec. 3.4 on Fig. 5a: dE_max "decreases rapidly from the initial 54.83 Nm and
    # eventually ends up oscillating about the asymptotic value dE_max(inf) ≈ 21 Nm".
    "fig5a_dE_initial": "54.83",
    "fig5a_dE_inf": "21",
    # sec. 5.5 on Fig. 10b: "The numerical results between alpha = -50 deg and alpha = -60
    # deg are very erratic because this region is essentially on the border between the
    # fast and slow recoveries".
    "erratic_alpha": ("50", "60"),
}
#: 001 sec. 5.5: the "average absolute differences" [N m] between the numerical
#: dE_max(inf) and eq. (48), by torque line: Figs. 9a (T1 = 20), 9b (T1 = 30): "5.5 versus
#: 7.0"; Figs. 10a (|T| = 30), 10b (|T| = 16): "1.5 and 16.4 Nm" (ERRATA E-001-F9, F10).
MEAN_ABS_DIFF_001 = {"T1=20": "7.0", "T1=30": "5.5", "|T|=30": "1.5", "|T|=16": "16.4"}
