"""The reference paper's reported results, for the report to put beside ours.

Numbers as printed in the paper (section 4, Tables 3-6, and the text of
section 4.2 and the conclusions). Nothing here is used to compute or tune a
result of this bench: it is only printed next to them.
"""

from __future__ import annotations

from tcu.strategies.registry import STRATEGY_NAMES

#: the paper compares the same three strategies the TCU runs (its "no active
#: control", PID and IMSR), in the registry's order
STRATEGIES = STRATEGY_NAMES
ROWS = ("t0_t1_ms", "t1_t2_ms", "t2_t3_ms", "t3_t4_ms", "total_ms", "max_jerk")
ROW_LABELS = {
    "t0_t1_ms": "t0~t1 (ms)",
    "t1_t2_ms": "t1~t2 (ms)",
    "t2_t3_ms": "t2~t3 (ms)",
    "t3_t4_ms": "t3~t4 (ms)",
    "engage_ms": "engage t3~t3e (ms)",
    "total_ms": "Total shift time (ms)",
    "max_jerk": "Maximum jerk (m/s^3)",
    "friction_work_j": "Friction work (J)",
}

#: Table 3: simulation condition 1 (4 -> 5, engine started through the clutch)
TABLE3: dict[str, dict[str, float]] = {
    "none": {
        "t0_t1_ms": 120,
        "t1_t2_ms": 100,
        "t2_t3_ms": 140,
        "t3_t4_ms": 370,
        "total_ms": 730,
        "max_jerk": -19.83,
    },
    "pid": {
        "t0_t1_ms": 70,
        "t1_t2_ms": 100,
        "t2_t3_ms": 60,
        "t3_t4_ms": 330,
        "total_ms": 560,
        "max_jerk": -15.36,
    },
    "imsr": {
        "t0_t1_ms": 60,
        "t1_t2_ms": 60,
        "t2_t3_ms": 50,
        "t3_t4_ms": 170,
        "total_ms": 340,
        "max_jerk": -7.58,
    },
}

#: Simulation condition 2 (IMSR only; section 4.2 text)
SIM2: dict[str, dict[str, float]] = {
    "sim2-heavy": {"total_ms": 350, "t2_t3_ms": 60, "max_jerk": 8.53},
    "sim2-light": {"total_ms": 420, "t2_t3_ms": 60, "max_jerk": 9.56},
}

_SHIFTS = ("1-2", "2-3", "3-4", "4-5", "5-6", "6-7", "7-8")


def _table(rows: dict[str, tuple[float, ...]]) -> dict[str, dict[str, float]]:
    return {
        shift: {row: values[i] for row, values in rows.items()} for i, shift in enumerate(_SHIFTS)
    }


#: Tables 4-6: bench test, accelerating upshifts, per shift
TABLES_4_6: dict[str, dict[str, dict[str, float]]] = {
    "none": _table(
        {
            "t0_t1_ms": (100, 115, 102, 120, 105, 115, 110),
            "t1_t2_ms": (107, 115, 115, 112, 106, 115, 112),
            "t2_t3_ms": (155, 160, 137, 165, 178, 165, 158),
            "t3_t4_ms": (342, 352, 335, 350, 330, 342, 335),
            "total_ms": (704, 742, 689, 747, 719, 737, 715),
            "max_jerk": (17.50, 8.48, 19.82, 15.35, 11.56, 14.27, 16.62),
            "friction_work_j": (9453.20, 9885.36, 8999.76, 8750.96, 9940.74, 8867.32, 9263.12),
        }
    ),
    "pid": _table(
        {
            "t0_t1_ms": (102, 115, 100, 112, 102, 115, 102),
            "t1_t2_ms": (65, 62, 60, 60, 58, 60, 70),
            "t2_t3_ms": (46, 51, 50, 50, 48, 52, 56),
            "t3_t4_ms": (340, 338, 329, 353, 320, 365, 330),
            "total_ms": (553, 566, 539, 575, 528, 592, 558),
            "max_jerk": (11.36, 11.55, 13.50, 10.60, 15.38, 9.85, 9.58),
            "friction_work_j": (9352.58, 9016.18, 8540.13, 9469.58, 8562.67, 9003.98, 8563.28),
        }
    ),
    "imsr": _table(
        {
            "t0_t1_ms": (110, 100, 108, 100, 120, 120, 107),
            "t1_t2_ms": (82, 65, 60, 66, 68, 62, 67),
            "t2_t3_ms": (50, 52, 55, 46, 52, 51, 50),
            "t3_t4_ms": (227, 205, 215, 237, 205, 220, 220),
            "total_ms": (469, 422, 438, 449, 445, 453, 444),
            "max_jerk": (6.65, 7.78, 7.60, 8.09, 6.88, 7.81, 6.78),
            "friction_work_j": (434.88, 300.96, 243.36, 207.32, 399.16, 305.46, 320.18),
        }
    ),
}

#: Improvement ratios the paper states (conclusions, section 4.3)
RATIOS = {
    "jerk_imsr_vs_none_pct": 61.8,
    "jerk_pid_vs_none_pct": 22.5,  # (19.83 - 15.36) / 19.83: "anti-jerk ... under PID control"
    "total_imsr_vs_none_pct": 53.4,
    "total_imsr_vs_pid_pct": 39.3,
    # "average friction work is reduced by about 96.7%" (Tables 4-6; vs none: 96.6 % of
    # the mean, vs PID 96.5 %: the paper does not say which)
    "friction_work_imsr_reduction_pct": 96.7,
}
