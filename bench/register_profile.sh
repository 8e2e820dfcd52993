#!/usr/bin/env bash
# Where pnp-dem's and homography's time goes (issue #26): synth urban views at 1 Mpx (1024x768) and
# 12 Mpx (4000x3000) against a 1 Mpx (1024^2) and a 16 Mpx (4096^2) reference tile of the same
# ~500 m, registered by `skyreg bench`; prints each registration's stage seconds from its summary.
# With OLD=path/to/an/older/skyreg it registers every set with that build too, in the same run,
# prints each stage's old/new ratio and says whether the predictions are identical.
#   [OLD=...] [SETS="1024x768:1024 ..."] bash bench/register_profile.sh [BUILD] [VIEWS] [EXTRA SYNTH ARGS...]
#   (e.g. --sat-sensor web for the slow round-3 views)
set -euo pipefail
build=${1:-build}
views=${2:-2}
shift $(( $# > 2 ? 2 : $# ))
here=$(cd "$(dirname "$0")/.." && pwd)
skyreg="$here/$build/skyreg"
[ -x "$skyreg" ] || { echo "register_profile.sh: $skyreg not built" >&2; exit 1; }
old=${OLD:-}
[ -z "$old" ] || [ -x "$old" ] || { echo "register_profile.sh: OLD=$old is not an executable" >&2; exit 1; }
sets=${SETS:-"1024x768:1024 1024x768:4096 4000x3000:1024 4000x3000:4096"}
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
for s in $sets; do
  q=${s%%:*} t=${s##*:}
  d="$work/q${q}_t$t"
  "$skyreg" synth -q --preset urban --scenes 1 --views "$views" --seed 20261221 --size "$q" --tile-px "$t" "$@" --out "$d" >/dev/null
  "$skyreg" bench -q --data "$d" --split all --methods homography,pnp-dem --out "$d/new" >/dev/null 2>&1 || true
  [ -z "$old" ] || "$old" bench -q --data "$d" --split all --methods homography,pnp-dem --out "$d/old" >/dev/null 2>&1 || true
  python3 - "$d" "$q" "$t" <<'PY'
import json, os, sys
root, q, t = sys.argv[1:4]
def load(which, m):
    p = os.path.join(root, which, m, "summaries.json")
    return json.load(open(p)) if os.path.exists(p) else None
for m in ("homography", "pnp-dem"):
    new, old = load("new", m), load("old", m)
    if new is None:
        print(f"query {q} tile {t}^2 {m}: no summaries"); continue
    for i, s in enumerate(new):
        tm = s.get("timings", {})
        ot = old[i].get("timings", {}) if old else {}
        def cell(k, v):
            return f"{k[:-2]} {v:.2f}" + (f" (old {ot[k]:.2f}, {ot[k] / v:.2f}x)" if k in ot and v > 0 else "")
        stages = ", ".join(cell(k, v) for k, v in tm.items() if k != "total_s")
        total = cell("total_s", tm.get("total_s", 0))
        print(f"query {q} tile {t}^2 {m:<10} {os.path.basename(s['query'])}: ok={s.get('ok')} "
              f"round={s.get('search_round', '-')} {total} | {stages}")
    if old is not None:
        same = open(os.path.join(root, "new", m, "per_image.csv")).read() == open(os.path.join(root, "old", m, "per_image.csv")).read()
        print(f"query {q} tile {t}^2 {m:<10} predictions {'identical' if same else 'DIFFER'} to the old build's (per_image.csv)")
PY
done
