#!/usr/bin/env bash
# Live parity check: fresh random cases (a new seed each run, printed), the independent NumPy
# protocol, and `skyreg eval`; every per-image number must agree within 1e-3 m.
# Usage: check_parity.sh SKYREG_BINARY [SEED]. Exit 77 (ctest: skipped) without NumPy/OpenCV for Python.
set -euo pipefail
bin=$1
seed=${2:-$(( $(date +%s%N) % 1000000007 ))}
here=$(cd "$(dirname "$0")" && pwd)
py=/usr/bin/python3
[ -x "$py" ] || py=python3
"$py" -c "import numpy, cv2" 2>/dev/null || { echo "numpy/cv2 for python3 missing: skipped"; exit 77; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "seed $seed"
"$py" "$here/make_eval_cases.py" "$work/cases" "$seed" 3
"$py" "$here/numpy_protocol.py" "$work/cases/gt" "$work/cases/pred" "$work/ref.json"
"$bin" eval -q --gt "$work/cases/gt" --pred "$work/cases/pred" --json "$work/ours.json" > /dev/null 2>&1
"$py" - "$work/ref.json" "$work/ours.json" <<'PY'
import json, sys
ref, ours = (json.load(open(p)) for p in sys.argv[1:3])
rows = {r["name"]: r for r in ours["per_image"]}
worst, bad = 0.0, []
for r in ref["per_image"]:
    o = rows[r["name"]]
    if o["status"] != r["status"]:
        bad.append(f'{r["name"]}: status {o["status"]} != {r["status"]}')
    for k in ("dense_median_m", "dense_mean_m", "dense_p95_m", "median_gps_m"):
        if (k in r) != (o.get(k) is not None):
            bad.append(f'{r["name"]}: {k} present in one only')
        elif k in r:
            worst = max(worst, abs(r[k] - o[k]))
            if abs(r[k] - o[k]) > 1e-3:
                bad.append(f'{r["name"]}: {k} {o[k]} != {r[k]}')
for p in ("dense", "median_gps"):
    if abs(ref[p]["mean_ge_m"] - ours[p]["mean_ge_m"]) > 1e-3 or ref[p]["recall"] != ours[p]["recall"]:
        bad.append(f"{p} totals differ")
print(f"{len(ref['per_image'])} images, worst per-image difference {worst:.3g} m")
if bad:
    print("\n".join(bad))
    sys.exit(1)
PY
