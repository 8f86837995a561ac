#!/usr/bin/env python3
"""Issue #10's target matrix for the quarter-car bank filter: every braking regime × road ×
sensor set through `canekf validate --json`, printed as one Markdown table (the one in
docs/ESTIMATOR.md, "Regimes and roads").

usage: scripts/bank_matrix.py [--runs N] [--seed S] [--regimes A,B] [--sensors with,without]
                              [--json FILE] [CANEKF]      (default: target/release/canekf)

Roads: the four Table 1 curves (the filter's own), Kiencke & Nielsen's full-precision
Burckhardt table (only with `--roads ...,kiencke`: within 0.005 of Table 1, its figures are
Table 1's), the Burckhardt fits to MathWorks' Magic Formula coefficients (no
cobblestone), and friction between the classes (`--between CLASS:0.3`: the curve moved 30 %
of the way toward a neighbouring class, so the nearer class — the start — is the right
claim). Sensors: wheel speeds + brake torque with a_x ("+ a_x") and without.

Columns: fraction of runs ending with a class claimed at p ≥ 0.9 and the fraction of those
right ("–": no claim); mass RMSE at the end (% of the truth); fraction of runs whose final
±3σ covers the true mass; runs over 3σ that the health flag left ok; the run-averaged NEES of
[ω, v, μ, m] (4 when consistent); v RMSE (m/s, v > 3 m/s, after 0.5 s); utilised-friction μ
RMSE after 0.5 s. A row misses a target if precision < 0.99, v RMSE > 0.1, or (decel) μ RMSE >
0.02, mass > 3 % (> 2 % ramp-hold/lock with a_x), coverage < 0.95 without a_x; those cells are
marked **bold**.
"""
import argparse
import json
import subprocess
import sys

REGIMES = ["slip-control", "decel", "ramp-hold", "lock"]
SENSORS = {
    "with": ("+ a_x", "wheel-speeds,brake,accel"),
    "without": ("no a_x", "wheel-speeds,brake"),
}
SHORT = {"dry-asphalt": "dry", "wet-asphalt": "wet", "cobblestone": "cobblestone", "snow": "snow"}
# (label prefix, extra validate arguments); each call covers the surfaces it names.
ROADS = [
    ("table1", []),
    ("kiencke", ["--coefficients", "kiencke"]),
    ("magic-formula", ["--coefficients", "magic-formula"]),
    ("→wet 0.3", ["--between", "wet-asphalt:0.3", "--surface", "dry-asphalt,snow"]),
    ("→dry 0.3", ["--between", "dry-asphalt:0.3", "--surface", "wet-asphalt,cobblestone"]),
    ("→snow 0.3", ["--between", "snow:0.3", "--surface", "wet-asphalt"]),
    ("→cobblestone 0.3", ["--between", "cobblestone:0.3", "--surface", "dry-asphalt"]),
]


def fmt(x, spec, bad=False):
    if x is None:
        return "–"
    s = format(x, spec)
    return f"**{s}**" if bad else s


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("canekf", nargs="?", default="target/release/canekf")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--regimes", default=",".join(REGIMES))
    ap.add_argument("--sensors", default="with,without")
    ap.add_argument("--roads", default=None,
                    help="comma-separated road labels (default all but kiencke)")
    ap.add_argument("--json", help="also write every validate JSON row here")
    a = ap.parse_args()
    roads = [r for r in ROADS if r[0] != "kiencke"]  # ≈ Table 1 (within 0.005): opt-in
    if a.roads:
        want = a.roads.split(",")
        roads = [r for r in ROADS if r[0] in want]
    print("| regime | sensors | road | claimed / precision | mass RMSE end % | ±3σ covers | "
          "silent >3σ | NEES | v RMSE m/s | μ RMSE |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    dump = []
    misses = 0
    for regime in a.regimes.split(","):
        for skey in a.sensors.split(","):
            slabel, sensors = SENSORS[skey]
            for rlabel, extra in roads:
                cmd = [a.canekf, "validate", "-q", "--json", "--runs", str(a.runs),
                       "--seed", str(a.seed), "--braking", regime, "--sensors", sensors] + extra
                out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
                for row in json.loads(out):
                    surf = SHORT.get(row["surface"], row["surface"])
                    road = surf if rlabel == "table1" else f"{rlabel}: {surf}" \
                        if not rlabel.startswith("→") else f"{surf} {rlabel}"
                    row.update(regime=regime, sensors=skey, road=road,
                               command=" ".join(["canekf"] + cmd[1:]))
                    dump.append(row)
                    prec = row["class_claim_precision"]
                    mass = row["mass_rmse_pct"][3]
                    cover = row["mass_cover_3sigma"]
                    mass_cap = 3.0 if regime == "decel" else 2.0
                    bad_prec = prec is not None and prec < 0.99
                    bad_v = row["v_rmse"] > 0.1
                    bad_mu = regime == "decel" and row["mu_rmse"] > 0.02
                    bad_mass = regime != "slip-control" and skey == "with" and mass > mass_cap
                    bad_cover = regime == "decel" and skey == "without" and cover < 0.95
                    misses += bad_prec + bad_v + bad_mu + bad_mass + bad_cover
                    print(f"| {regime} | {slabel} | {road} | "
                          f"{row['class_claimed']:.2f} / {fmt(prec, '.2f', bad_prec)} | "
                          f"{fmt(mass, '.2f', bad_mass)} | {fmt(cover, '.2f', bad_cover)} | "
                          f"{row['silent_failures']} | {row['nees_mean']:.1f} | "
                          f"{fmt(row['v_rmse'], '.3f', bad_v)} | "
                          f"{fmt(row['mu_rmse'], '.4f', bad_mu)} |")
                    sys.stdout.flush()
    print(f"\n{misses} target cells missed ({a.runs} runs per row, seed {a.seed}).")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dump, f, indent=1)


if __name__ == "__main__":
    main()
