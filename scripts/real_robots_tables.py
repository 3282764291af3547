import json, sys, glob
import numpy as np
r = json.load(open(glob.glob(sys.argv[1] + "/real_robots/paper-*/results.json")[0]))
from i2f_tutorial import estimators
from i2f_tutorial.plots import BASELINE_LABELS, median_over_joints as med
lab = estimators.labels()
def L(n): return BASELINE_LABELS.get(n, lab.get(n, n)).replace("$_{FD}$", "_FD")
def f(x): return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.3g}"
out = []
for log in ("ur10", "panda"):
    ss = sorted([s for s in r["settings"] if s.startswith(log + ":")], key=lambda s: float(s.split(":")[1]))
    s = ss[-1]; p = r["settings"][s]; sec = s.split(":")[1]
    ks = p["kstep"]; h = ks["horizons_s"]; i1 = min(range(len(h)), key=lambda i: abs(h[i] - 0.1))
    out.append(f"\n**{'Real UR10' if log == 'ur10' else 'Real Panda'}, trained on {sec} s** ({p['n_train']} samples at {p['train_rate']:g} Hz; {p['n_test']} test samples): "
               "nMSE median over joints (1 = the test segment's own mean), B̂ not PD on test states, median k-step position error (rad; \"stopped\": more than half the rollouts stopped)\n")
    out.append(f"| estimator | torque nMSE | q̈ nMSE | B̂ not PD | k-step {h[i1]:.2g} s | k-step {h[-1]:.2g} s |")
    out.append("|---|---|---|---|---|---|")
    rows = {**{f"baseline:{b}": v for b, v in p["baselines"].items()}, **p["estimators"]}
    for n, e in rows.items():
        if e.get("status", "ok") != "ok":
            out.append(f"| {L(n)} | failed: {e['error'][:40]} | | | | |"); continue
        k = ks.get(n.replace("baseline:", "")) if n in ("baseline:nominal", "baseline:zero_acc") else ks.get(n)
        k1 = k5 = "–"
        if isinstance(k, dict) and k.get("status") == "ok":
            k1 = "stopped" if k["median"][i1] is None else f"{k['median'][i1]:.3g}"
            k5 = "stopped" if k["median"][-1] is None else f"{k['median'][-1]:.3g}"
        if n == "prior":
            continue  # the same numbers as the nominal baseline
        tq = f(med(e["torque"]["nmse_per_joint"])) if "torque" in e else "–"
        ac = f(med(e["acc"]["nmse_per_joint"])) if "acc" in e else "–"
        npd = f"{e['not_pd']}/{p['n_test']}" if e.get("not_pd") is not None else "–"
        out.append(f"| {L(n)} | {tq} | {ac} | {npd} | {k1} | {k5} |")
    out.append(f"\nTorque nMSE (median over joints) against the training seconds, {log}:\n")
    names = ["baseline:mean", "baseline:nearest", "ls", "se", "gip", "sp_prior"]
    out.append("| seconds | " + " | ".join(L(n) for n in names) + " | GIP, worst joint | GIP q̈ nMSE | SE_FD q̈ nMSE |")
    out.append("|---" * (len(names) + 4) + "|")
    for s in ss:
        x = s.split(":")[1]
        cells = [f(med(r["torque_nmse"][log].get(n, {}).get(x))) for n in names]
        gw = max(v for v in r["torque_nmse"][log]["gip"][x] if v is not None)
        out.append(f"| {x} | " + " | ".join(cells) + f" | {f(gw)} | {f(med(r['acc_nmse'][log]['gip'].get(x)))} | {f(med(r['acc_nmse'][log]['se_fd'].get(x)))} |")
print("\n".join(out))
print("\nwall_s_total", r["wall_s_total"], "failed", r["failed"])
