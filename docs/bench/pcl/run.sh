#!/usr/bin/env bash
# PCL 1.13 and weldseam timed side by side on the same PCD files, alternating, one thread each.
# usage: docs/bench/pcl/run.sh OUTDIR [ROUNDS=2] [REPEAT=10]   (needs Debian's libpcl-dev, g++, .venv)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=$1 rounds=${2:-2} repeat=${3:-10}
py=${PYTHON:-$here/../../../.venv/bin/python}
mkdir -p "$out/clouds"
g++ -std=c++17 -O3 -o "$out/pcl_bench" "$here/pcl_bench.cpp" -I/usr/include/pcl-1.13 -I/usr/include/eigen3 \
  -lpcl_common -lpcl_io -lpcl_filters -lpcl_features -lpcl_search -lpcl_kdtree -lpcl_segmentation \
  -lpcl_sample_consensus
# the clouds weldseam bench times by default: the synthetic tabletops and the extract stage's frames
"$py" - "$out/clouds" <<'PY'
import sys
from weldseam.cloud.pcd import write_pcd
from weldseam.kernels.bench import builtin_clouds
from weldseam.seam.bench import builtin_frames
for c in builtin_clouds():
    write_pcd(f"{sys.argv[1]}/{c.name}.pcd", c.frame, encoding="binary")
for name, frame in builtin_frames():
    write_pcd(f"{sys.argv[1]}/{name}.pcd", frame, encoding="binary")
PY
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
synthetic=("$out"/clouds/synthetic_*.pcd) frames=("$out"/clouds/sim_*.pcd)
ws_cloud_args() { for f in "$@"; do printf -- '--cloud %s ' "$f"; done; }
for r in $(seq 1 "$rounds"); do
  "$out/pcl_bench" stages "$repeat" "${synthetic[@]}" > "$out/pcl_stages_$r.jsonl" 2>/dev/null
  "$py" -m weldseam bench $(ws_cloud_args "${synthetic[@]}") --stage voxel --stage ransac_plane --stage cluster \
    --stage normals --stage edges --stage centroid_shift --repeat "$repeat" --json "$out/weldseam_stages_$r.json" > /dev/null
  "$out/pcl_bench" paper "$repeat" "${frames[@]}" > "$out/pcl_paper_$r.jsonl" 2>/dev/null
  "$py" -m weldseam bench $(ws_cloud_args "${frames[@]}") --stage extract --repeat "$repeat" \
    --json "$out/weldseam_extract_$r.json" > /dev/null
done
"$py" "$here/table.py" "$out"
