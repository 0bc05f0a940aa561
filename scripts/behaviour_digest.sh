#!/bin/bash
# Usage: scripts/behaviour_digest.sh POCO_BINARY OUTDIR
# The numbers a behaviour-preserving change must keep: `poco demo --quick` (SHA-256 of every
# checkpoint, EMA, optimiser, normaliser, pose-estimator and gate file; the metrics rows) and
# `poco eval --episodes 3` of the shipped models (timings stripped), as OUTDIR/digest.json.
# Run it with the binaries before and after a refactor and diff the two digests.
set -e
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=$(realpath "$1"); OUT=$2; rm -rf "$OUT"; mkdir -p "$OUT"
cp -r "$ROOT/models" "$OUT/models"
cd "$OUT"
$BIN demo --quick --no-models --out demo --json > demo.json 2> demo.err
for m in pocodp3-plug-insert dp3-plug-insert wo-poseest-plug-insert; do
  $BIN eval --run models/$m --episodes 3 --json > eval-$m.json 2> eval-$m.err
done
python3 - <<'PY'
import json,glob,hashlib,os,re
def strip(o):
    if isinstance(o,dict): return {k:strip(v) for k,v in o.items() if not re.search(r'(_ms|_s|seconds|time|wall|elapsed|latency|per_s|hz|date|path|dir)$',k)}
    if isinstance(o,list): return [strip(v) for v in o]
    return o
out={}
for f in sorted(glob.glob('*.json')):
    try: out[f]=strip(json.load(open(f)))
    except Exception as e: out[f]=str(e)
for f in sorted(glob.glob('demo/**/*.safetensors',recursive=True)):
    out[f]=hashlib.sha256(open(f,'rb').read()).hexdigest()
for f in sorted(glob.glob('demo/**/metrics.jsonl',recursive=True)):
    rows=[strip(json.loads(l)) for l in open(f)]
    out[f]=rows
json.dump(out,open('digest.json','w'),indent=1,sort_keys=True)
print(len(out),'entries')
PY
