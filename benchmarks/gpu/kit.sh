#!/usr/bin/env bash
# The GPU kit, made here (on the development machine): what benchmarks/gpu/run.sh needs on a lent
# GPU machine that this one cannot give it otherwise. That machine (the `device` tool) has
# Python 3.12 with numpy, scipy and rich, but no taichi, and nothing can be fetched there; it
# gets the working tree and the ignored paths a call carries (64 MiB in all). So .gpu/ holds
#   whl/    taichi and its two missing pure-Python needs (dill, colorama), cp312 manylinux wheels
#           (~54 MiB); zarr is not needed: the engines' layer imports without it (gkin/__init__)
#   cache/gkin-bench/   the inputs: the DEM's 2500-grain packing (benchmarks/dem.py) and the
#           Tab. II disks' and polygons' frame 0 (benchmarks/cd.py), made or copied here
# Usage (repo root, the venv active):  bash benchmarks/gpu/kit.sh
# then one call of the device tool:  run(command="bash benchmarks/gpu/run.sh", carry=[".gpu"],
#   timeout_s=360)   — see run.sh for what it measures and writes.
set -euo pipefail
cd "$(dirname "$0")/../.."
KIT=.gpu
TAICHI="$(python -m pip show taichi 2>/dev/null | sed -n 's/^Version: //p')"
mkdir -p "$KIT/whl" "$KIT/cache/gkin-bench"
python -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d "$KIT/whl" \
  "taichi==$TAICHI" dill colorama
# the inputs, from this machine's benchmark cache (made here where missing: minutes, one thread)
XDG="${XDG_CACHE_HOME:-$HOME/.cache}"
python - "$KIT/cache" <<'PY'
import importlib.util, os, shutil, subprocess, sys
from pathlib import Path
kit = Path(sys.argv[1]) / "gkin-bench"
spec = importlib.util.spec_from_file_location("bench_dem", "benchmarks/dem.py")
dem = importlib.util.module_from_spec(spec); spec.loader.exec_module(dem)
if not os.path.exists(dem._cache(dem.TILE)):
    subprocess.run([sys.executable, "benchmarks/dem.py", "--child", "--prepare", "--n", str(dem.TILE)], check=True)
shutil.copy2(dem._cache(dem.TILE), kit)
spec = importlib.util.spec_from_file_location("bench_cd", "benchmarks/cd.py")
cd = importlib.util.module_from_spec(spec); spec.loader.exec_module(cd)
from gkin.core import config
for shape in ("disks", "polygons"):
    cfg = config.load(Path("configs") / f"cd_tab2_{shape}.toml")
    cache = cd._sample_cache(cfg.run_id())
    if not cache.exists():
        subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, 'benchmarks'); import cd; "
                        "from gkin.engines.shared import backend; backend.init('cpu', 1, 'f64'); "
                        f"cd.sample({shape!r}, 'out/rotation.zarr')"], check=True)
    shutil.copy2(cache, kit)
PY
ls -la "$KIT/whl" "$KIT/cache/gkin-bench"
total=$(( $(git ls-files -z -co --exclude-standard | xargs -0 cat | wc -c) + $(du -sb "$KIT" | cut -f1) ))
echo "kit: the working tree and $KIT come to $(( total / 1048576 )) MiB (the device's limit: 64 MiB)"
[ "$total" -lt $(( 64 * 1048576 )) ] || { echo "kit: too large to travel" >&2; exit 1; }
