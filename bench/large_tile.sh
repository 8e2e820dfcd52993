#!/usr/bin/env bash
# A county-size orthophoto: a 20000 x 20000 px tiled, compressed GeoTIFF with overviews (UTM 16N,
# 1 m pixels), made here from synthetic tiles (not committed), with one synth scene's tile at its
# centre and 1599 tiles of other scenes around it. `skyreg register --prior` reads a window around
# the drone: its peak RSS and time, against the same registration on the scene's own 500 px tile,
# and against loading a whole tile (a 5000 x 5000 px crop: the 20000 px one would need ~16x that).
#   bash bench/large_tile.sh [BUILD] [WORKDIR]
set -euo pipefail
build=${1:-build}
work=${2:-$(mktemp -d)}
skyreg="$(cd "$build" && pwd)/skyreg"
mkdir -p "$work"
cd "$work"
echo "== large tile benchmark in $work ($(nproc) cores)"

# The scene (seed 4: Chicago) on a UTM grid, and the filler: 8 other scenes' tiles on the same grid kind.
"$skyreg" synth -q --preset urban --scenes 1 --views 1 --seed 4 --tile-crs utm --out scene
"$skyreg" synth -q --preset urban --scenes 8 --views 1 --seed 77 --tile-crs utm --out filler
ref=scene/scene_000/reference
read -r gx gy < <(python3 - "$ref/tile.tif" <<'EOF'
import subprocess, sys, json
info = json.loads(subprocess.check_output(["gdalinfo", "-json", sys.argv[1]]))
gt = info["geoTransform"]
print(gt[0], gt[3])
EOF
)
N=20000; T=500; C=$(( (N / T / 2) * T ))  # the scene's tile at a multiple of 500 px near the centre
python3 - "$N" "$T" "$C" "$gx" "$gy" "$ref/tile.tif" filler <<'EOF' > county.vrt
import sys, glob
N, T, C = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
gx, gy, tile, filler = float(sys.argv[4]), float(sys.argv[5]), sys.argv[6], sys.argv[7]
fill = sorted(glob.glob(filler + "/scene_*/reference/tile.tif"))
print(f'<VRTDataset rasterXSize="{N}" rasterYSize="{N}"><SRS>EPSG:32616</SRS>')
print(f'<GeoTransform>{gx - C!r}, 1, 0, {gy + C!r}, 0, -1</GeoTransform>')
for b in (1, 2, 3):
    print(f'<VRTRasterBand dataType="Byte" band="{b}">')
    k = 0
    for r in range(0, N, T):
        for c in range(0, N, T):
            src = tile if (r, c) == (C, C) else fill[k % len(fill)]
            k += 1
            print(f'<SimpleSource><SourceFilename relativeToVRT="0">{src}</SourceFilename><SourceBand>{b}</SourceBand>'
                  f'<SrcRect xOff="0" yOff="0" xSize="{T}" ySize="{T}"/><DstRect xOff="{c}" yOff="{r}" xSize="{T}" ySize="{T}"/></SimpleSource>')
    print('</VRTRasterBand>')
print('</VRTDataset>')
EOF
/usr/bin/time -f "%e" -o make_s.txt sh -c "gdal_translate -q -co TILED=YES -co COMPRESS=DEFLATE -co BIGTIFF=YES \
  -co NUM_THREADS=ALL_CPUS county.vrt county.tif && gdaladdo -q -r average county.tif 2 4 8 16 32"
echo "made county.tif: $(du -h county.tif | cut -f1), ${N}x${N} px, overviews 2-32 ($(cat make_s.txt) s)"
"$skyreg" info county.tif | head -3

lat=$(python3 -c "import json;print(json.load(open('scene/manifest.json'))['scenes'][0]['origin'][0])")
lon=$(python3 -c "import json;print(json.load(open('scene/manifest.json'))['scenes'][0]['origin'][1])")
q=scene/scene_000/queries/query_000
measure() {  # name, args...
  local name=$1; shift
  local dir="out_${name//[^a-z0-9]/_}"
  /usr/bin/time -f "%e %M" -o t.txt "$skyreg" register --query $q.png "$@" --out "$dir" >/dev/null 2>err.txt || true
  if [ -f "$dir/latlon.npz" ]; then
    "$skyreg" eval -q --gt $q.npz --pred "$dir/latlon.npz" --json "$dir/e.json" >/dev/null
  else
    echo '{"dense": {"mean_ge_m": null}}' > "$dir/e.json"
  fi
  read -r wall kb < <(tail -1 t.txt)
  python3 - "$name" "$wall" "$kb" "$dir" <<'EOF'
import json, sys
name, wall, kb, out = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
s = json.load(open(out + "/summary.json")); e = json.load(open(out + "/e.json"))
g = s.get("reference_grid", {})
ge = e["dense"]["mean_ge_m"]
print(f"{name:40s} {wall:7.2f} s  peak RSS {kb / 1024:6.0f} MB  reference {g.get('window', ['-'])[2:]} px"
      f" (scale {g.get('scale', 1):.2f})  " + (f"GE {ge:.2f} m" if ge is not None else "failed: " + s.get("failure", "")[:60]))
EOF
}
echo "== register (wall time, peak resident memory, reference read, mean pixel-wise error)"
# homography needs no DSM (the scene's DSM covers its own 500 px only); pnp-dem takes the scene's.
measure "homography, county.tif --prior (250 m)" --reference county.tif --prior "$lat,$lon" --method homography
measure "homography, the scene's own tile" --reference "$ref/tile.tif" --method homography
measure "pnp-dem, county.tif --prior (250 m)" --reference county.tif --dem "$ref/dsm.tif" --prior "$lat,$lon" \
  --method pnp-dem
measure "pnp-dem, the scene's own tile" --reference "$ref/tile.tif" --dem "$ref/dsm.tif" --method pnp-dem
# Wider windows, read at 1600 px (--max-ref-side's default) from the overviews: 4 km at 1/2.5, 20 km at
# 1/12; and the 4 km one at native resolution (4000 px).
measure "homography, county.tif --prior 2 km" --reference county.tif --prior "$lat,$lon,2000" --method homography
measure "pnp-dem, county.tif --prior 2 km, flat" --reference county.tif --prior "$lat,$lon,2000" --ground-alt 180 \
  --method pnp-dem
measure "homography, county.tif --prior 10 km" --reference county.tif --prior "$lat,$lon,10000" --method homography
measure "homography, --prior 2 km, native 4000 px" --reference county.tif --prior "$lat,$lon,2000" --max-ref-side 0 \
  --method homography
# Loading a whole tile, as before windows: a 5000 x 5000 px crop of the county (25 Mpx, under the
# 36 Mpx a whole read allows) at native resolution.
gdal_translate -q -co TILED=YES -srcwin $((C - 2250)) $((C - 2250)) 5000 5000 county.tif crop5000.tif
measure "homography, 5000 px tile read whole" --reference crop5000.tif --max-ref-side 0 --method homography
echo "(the 20000 px tile read whole would hold 16x the 5000 px one's reference: refused, see --prior)"
"$skyreg" register --query $q.png --reference county.tif --method homography --out out_refused 2>&1 | tail -1 || true
