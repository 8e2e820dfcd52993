#!/usr/bin/env bash
# Where pnp-dem's and homography's time goes (issue #26): synth urban views at 1 Mpx (1024x768) and
# 12 Mpx (4000x3000) against a 1 Mpx (1024^2) and a 16 Mpx (4096^2) reference tile of the same
# ~500 m, registered by `skyreg bench`; prints each registration's stage seconds from its summary.
#   bash bench/register_profile.sh [BUILD] [VIEWS] [EXTRA SYNTH ARGS...]   (e.g. --sat-sensor web)
set -euo pipefail
build=${1:-build}
views=${2:-2}
shift $(( $# > 2 ? 2 : $# ))
here=$(cd "$(dirname "$0")/.." && pwd)
skyreg="$here/$build/skyreg"
[ -x "$skyreg" ] || { echo "register_profile.sh: $skyreg not built" >&2; exit 1; }
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
for q in 1024x768 4000x3000; do
  for t in 1024 4096; do
    d="$work/q${q}_t$t"
    "$skyreg" synth -q --preset urban --scenes 1 --views "$views" --seed 20261221 --size "$q" --tile-px "$t" "$@" --out "$d" >/dev/null
    "$skyreg" bench -q --data "$d" --split all --methods homography,pnp-dem --out "$d/bench" >/dev/null 2>&1 || true
    python3 - "$d/bench" "$q" "$t" <<'PY'
import json, os, sys
root, q, t = sys.argv[1:4]
for m in ("homography", "pnp-dem"):
    p = os.path.join(root, m, "summaries.json")
    if not os.path.exists(p):
        print(f"query {q} tile {t}^2 {m}: no summaries"); continue
    for s in json.load(open(p)):
        tm = s.get("timings", {})
        stages = ", ".join(f"{k[:-2]} {v:.2f}" for k, v in tm.items() if k != "total_s")
        print(f"query {q} tile {t}^2 {m:<10} {os.path.basename(s['query'])}: ok={s.get('ok')} round={s.get('search_round', '-')} "
              f"total {tm.get('total_s', 0):.2f} s | {stages}")
PY
  done
done
