#!/usr/bin/env bash
# cmake --install into a fresh prefix, moved elsewhere after installing: the installed CLI must use
# the prefix's own plugin and weights (not the build tree's), register a view, and a program of a
# user's own must build against the package (find_package(skyreg)) and register with it.
# Usage: check_install.sh BUILD_DIR WORK_DIR
set -euo pipefail
build=$(cd "$1" && pwd) work=$2
here=$(cd "$(dirname "$0")" && pwd)
rm -rf "$work" && mkdir -p "$work"
cmake --install "$build" --prefix "$work/installed" >"$work/install.log"
mv "$work/installed" "$work/moved"  # an installed tree stays usable wherever it is put
prefix=$(realpath "$work/moved")
libdir=$(sed -n 's/^CMAKE_INSTALL_LIBDIR:[A-Z]*=//p' "$build/CMakeCache.txt")
fail() { echo "FAIL: $*" >&2; exit 1; }

version=$("$prefix/bin/skyreg" --version)
echo "$version"
grep -qx "network plugin: $prefix/$libdir/skyreg/libskyreg_torch.so" <<<"$version" || fail "the plugin is not the prefix's"
grep -qx "learned-feature weights: $prefix/share/skyreg/models" <<<"$version" || fail "the weights are not the prefix's"
for f in include/skyreg/pipeline/register.hpp $libdir/cmake/skyreg/skyregConfig.cmake share/skyreg/models/aliked/LICENSE \
         share/skyreg/tools/convert_checkpoint.py; do
  [[ -f $prefix/$f ]] || fail "$f not installed"
done
if grep -rlq "include <torch" "$prefix/include"; then fail "a header that needs libtorch is installed"; fi
# Every skyreg header an installed header includes is installed too.
missing=$(grep -rhoE '#include "skyreg/[^"]+"' "$prefix/include" | sed -E 's/#include "(.*)"/\1/' | sort -u |
          while read -r h; do [[ -f $prefix/include/$h ]] || echo "$h"; done)
[[ -z $missing ]] || fail "installed headers include headers that are not installed: $missing"
# The installed CLI and libraries name no build-tree file (they would use it while it lasts).
if grep -lq -- "$build" "$prefix/bin/skyreg" "$prefix"/$libdir/libskyreg_*.a; then
  fail "names the build tree: $(grep -l -- "$build" "$prefix/bin/skyreg" "$prefix"/$libdir/libskyreg_*.a)"
fi
# A plugin the user names is the only one tried.
none=$(SKYREG_TORCH_PLUGIN=$work/absent.so "$prefix/bin/skyreg" --version | grep "^network plugin")
[[ $none == "network plugin: none (the network needs libskyreg_torch.so"*"$work/absent.so: absent)" ]] || fail "$none"

# The installed CLI, with a learned descriptor (the plugin and its weights from the prefix).
"$prefix/bin/skyreg" synth --preset demo --views 1 --seed 11 --out "$work/synth" >/dev/null 2>&1
scene=$work/synth/scene_000
"$prefix/bin/skyreg" register --query "$scene/queries/query_000.png" --reference "$scene/reference/tile.tif" \
  --dem "$scene/reference/dsm.tif" --method pnp-dem --detector sift-hardtfeat --out "$work/registered" >/dev/null
[[ -f $work/registered/latlon.tif ]] || fail "the installed CLI wrote no latlon.tif"
"$prefix/bin/skyreg" eval --pred "$work/registered/latlon.npz" --gt "$scene/queries/query_000.npz"

# A program of one's own against the package.
cmake -S "$here/consumer" -B "$work/consumer" -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_BUILD_TYPE=Release >"$work/consumer.log"
cmake --build "$work/consumer" -j "$(nproc)" >>"$work/consumer.log" || { tail -30 "$work/consumer.log"; fail "the consumer did not build"; }
out=$("$work/consumer/register_demo" "$work/consumer_synth")  # the package names its plugin
echo "$out"
grep -qx "plugin: $prefix/$libdir/skyreg/libskyreg_torch.so" <<<"$out" || fail "the consumer did not use the prefix's plugin"
awk '/median error/ { if ($NF + 0 > 5) bad = 1; n++ } END { exit (bad || n != 2) }' <<<"$out" || fail "a registration is off"
echo "install: ok"
