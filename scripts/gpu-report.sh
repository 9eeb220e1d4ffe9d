#!/usr/bin/env bash
# gpu-report.sh: what to run on a machine with a real GPU, in one go (docs/gpu.md, "Real
# GPUs"). Prints the adapter, runs the GPU cross-check tests, then `bgn bench --quick` on
# the GPU and the fast CPU backend side by side at B in {4096, 16384, 65536, 262144} x
# J in {64, 256, 1024} for f32, f32 arithmetic on f64 and fixed-point positions and f64, plus one
# profiled f32 pass (device time per kernel). JSON and text go to the output directory.
#
# Usage: scripts/gpu-report.sh [OUT_DIR]        (default: gpu-report-out)
# Environment (for a smoke run of the script itself, or a narrower report):
#   BGN_REPORT_CURVES   comma list of B          (default 4096,16384,65536,262144)
#   BGN_REPORT_NODES    comma list of J          (default 64,256,1024)
#   BGN_REPORT_MAX_NODES  skip points with more nodes than this (default 2^28, the whole
#                       grid; the bench's time box still skips what would be too slow)
#   BGN_REPORT_SKIP_TESTS=1  do not run the GPU tests
#   BGN_REPORT_NO_PROFILE=1  no profiled pass
# The time box of `--quick` (1.2 s per repeat) keeps the bench part to a few minutes on a
# real GPU; on a software adapter (lavapipe) most large points are skipped with the reason.

set -euo pipefail

out="${1:-gpu-report-out}"
curves="${BGN_REPORT_CURVES:-4096,16384,65536,262144}"
nodes="${BGN_REPORT_NODES:-64,256,1024}"
max_nodes="${BGN_REPORT_MAX_NODES:-268435456}"

cd "$(dirname "$0")/.."
mkdir -p "$out"
started=$(date +%s)

section() { printf '\n=== %s ===\n' "$*"; }

section "machine"
uname -a
date -u
git log -1 --format='commit %H (%cd)' 2>/dev/null || true
if command -v nproc >/dev/null; then echo "cores: $(nproc)"; fi
if command -v nvidia-smi >/dev/null; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || true
fi

section "adapter (vulkaninfo --summary)"
if command -v vulkaninfo >/dev/null; then
    vulkaninfo --summary 2>/dev/null || echo "vulkaninfo failed"
else
    echo "vulkaninfo not installed (apt-get install vulkan-tools)"
fi

section "build"
cargo build --release
bgn=target/release/bgn
if [[ -n "${CARGO_TARGET_DIR:-}" ]]; then bgn="$CARGO_TARGET_DIR/release/bgn"; fi

section "GPU tests (cargo test --release --test gpu --test profile)"
if [[ "${BGN_REPORT_SKIP_TESTS:-0}" == 1 ]]; then
    echo "skipped (BGN_REPORT_SKIP_TESTS=1)"
else
    # CI=true: a missing adapter or feature fails the tests instead of skipping them.
    CI=true cargo test --release --test gpu --test profile 2>&1 | tee "$out/tests.txt"
fi

# One bench run: tag, then the extra arguments.
bench() {
    local tag="$1"
    shift
    section "bench $tag: $*"
    "$bgn" bench --quick --curves "$curves" --nodes "$nodes" --max-nodes "$max_nodes" \
        --json "$out/bench-$tag.json" "$@" | tee "$out/bench-$tag.txt"
}

# Plain f32 on both (--positions f32: the GPU's default would store f64 or fixed point).
bench f32 --backend gpu,cpu --precision f32 --positions f32
# The step kernels with their node arrays in storage textures (the default on software
# adapters only; docs/gpu.md): the same bits, loaded and stored another way.
BGN_GPU_NODE_STORAGE=textures bench f32-textures --backend gpu --precision f32 --positions f32 \
    || echo "node textures: not available on this adapter (see the error above)"
# f32 arithmetic on f64 and on fixed-point positions (the GPU's accurate f32; the CPU
# rows say it has none).
bench f32-f64pos --backend gpu,cpu --precision f32 --positions f64
bench f32-fixed --backend gpu --precision f32 --positions fixed
bench f64 --backend gpu,cpu --precision f64
if [[ "${BGN_REPORT_NO_PROFILE:-0}" != 1 ]]; then
    bench f32-profile --backend gpu --precision f32 --positions f32 --profile
fi

section "adapter (as bgn reports it)"
grep -h '^adapter:' "$out"/bench-*.txt | sort -u || echo "no adapter line in the bench output"

section "summary: GPU vs CPU (M node-steps/s, median of the repeats)"
# Written by python3 where there is one (the JSON has everything; this is the table).
if command -v python3 >/dev/null; then
    python3 - "$out" <<'EOF' | tee "$out/summary.txt"
import json, pathlib, sys

out = pathlib.Path(sys.argv[1])
rows = {}
notes = []
for tag in ["f32", "f32-textures", "f32-f64pos", "f32-fixed", "f64"]:
    path = out / f"bench-{tag}.json"
    if not path.exists():
        continue
    rep = json.loads(path.read_text())
    for r in rep["records"]:
        key = (tag, r["curves"], r["nodes"])
        rows.setdefault(key, {})[r["backend"]] = r["node_steps_per_s"] / 1e6
    for s in rep["skipped"]:
        if s["backend"] == "gpu":
            notes.append(f"{tag} gpu B={s['curves']} J={s['nodes']}: {s['reason']}")
prof = {}
path = out / "bench-f32-profile.json"
if path.exists():
    for r in json.loads(path.read_text())["records"]:
        for k in r.get("profile") or []:
            prof[(r["curves"], r["nodes"])] = (k["kernel"], k["ns_per_node_step"], k["fraction_of_wall"])
print(f"{'prec':<12} {'B':>7} {'J':>5} {'gpu':>10} {'cpu':>10} {'gpu/cpu':>8}  profile (f32 gpu, --profile run)")
for (tag, b, j), v in sorted(rows.items(), key=lambda kv: (kv[0][0], kv[0][2], kv[0][1])):
    g, c = v.get("gpu"), v.get("cpu")
    if tag == "f32-textures":
        c = rows.get(("f32", b, j), {}).get("cpu")
    ratio = f"{g / c:.2f}x" if g and c else "-"
    if tag in ("f32-f64pos", "f32-fixed") and g and not c:
        # The CPU backends have no accurate-f32 variant; compare with their f64.
        c = rows.get(("f64", b, j), {}).get("cpu")
        ratio = f"{g / c:.2f}x vs cpu f64" if c else "-"
        c = None
    p = prof.get((b, j)) if tag == "f32" else None
    ptxt = f"{p[0]} {p[1]:.3f} ns/node-step, {100 * p[2]:.0f}% of wall" if p else ""
    gs = f"{g:.1f}" if g else "-"
    cs = f"{c:.1f}" if c else "-"
    print(f"{tag:<12} {b:>7} {j:>5} {gs:>10} {cs:>10} {ratio:>8}  {ptxt}")
for n in notes:
    print("skipped:", n)
EOF
else
    echo "python3 not found: see $out/bench-*.txt and $out/bench-*.json"
fi

echo
echo "done in $(( $(date +%s) - started )) s; output in $out/"
