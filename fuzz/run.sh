#!/usr/bin/env bash
# Coverage-guided fuzzing of the readers and the message decoder on stable Rust:
# libFuzzer (the libfuzzer-sys crate) with LLVM's sancov instrumentation switched on by
# RUSTFLAGS, no nightly flags.
#
#   fuzz/run.sh build                  build the libFuzzer binary (fuzz/libfuzzer/target)
#   fuzz/run.sh seeds                  write the seed inputs into fuzz/corpus/<target>/seed-*
#   fuzz/run.sh fuzz TARGET SECONDS    fuzz one target; a line per run in fuzz/runs.jsonl
#   fuzz/run.sh minimize TARGET        merge fuzz/corpus/TARGET into its smallest covering set
#   fuzz/run.sh summary                CPU minutes, runs, executions and crashes per target
#   fuzz/run.sh replay                 the corpus and the regressions through the targets
#                                      (cargo test -p d3former-fuzz; CI runs it)
#
# A crash leaves its input in fuzz/artifacts/TARGET/; fix the reader, then copy the input
# into fuzz/regressions/TARGET/ so that `replay` keeps it fixed. (Edit this file by
# replacing it, not in place, while fuzzing runs: bash reads a running script as it goes.)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
triple="$(rustc -vV | sed -n 's/^host: //p')"
bin="$here/libfuzzer/target/$triple/release/d3former-fuzz"
shared="${D3FORMER_SHARED_DATA:-$here/../../shared/data}"

case "${1:-}" in
build)
    export RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing -Cdebug-assertions -Coverflow-checks"
    # An explicit --target keeps RUSTFLAGS off build scripts and proc macros, which would
    # not link against libFuzzer's coverage hooks.
    cargo build --release --target "$triple" --manifest-path "$here/libfuzzer/Cargo.toml"
    ;;
seeds)
    cargo run -q -p d3former-fuzz --bin make-seeds -- "$here/corpus" "$shared"
    ;;
fuzz)
    target="$2" seconds="$3"
    mkdir -p "$here/corpus/$target" "$here/artifacts/$target"
    before=$(ls "$here/corpus/$target" | wc -l)
    crashes_before=$(ls "$here/artifacts/$target" | wc -l)
    log="$(mktemp)"
    # One process, one core: CPU time = wall time; -timeout catches hangs, -rss_limit_mb
    # and -malloc_limit_mb unbounded allocation.
    /usr/bin/time -f "%U %S" -o "$log.time" env FUZZ_TARGET="$target" "$bin" \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 \
        -max_len=65536 -print_final_stats=1 -artifact_prefix="$here/artifacts/$target/" \
        "$here/corpus/$target" >"$log" 2>&1 || true
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo 0)
    # GNU time puts "Command exited with non-zero status N" first when libFuzzer stops on a crash.
    read -r user sys < <(tail -1 "$log.time")
    crashes=$(( $(ls "$here/artifacts/$target" | wc -l) - crashes_before ))
    after=$(ls "$here/corpus/$target" | wc -l)
    printf '{"target":"%s","date":"%s","max_total_time_s":%s,"cpu_s":%s,"execs":%s,"cov":%s,"corpus_before":%s,"corpus_after":%s,"new_artifacts":%s}\n' \
        "$target" "$(date -u +%FT%TZ)" "$seconds" "$(echo "$user $sys" | awk '{printf "%.2f", $1 + $2}')" "${execs:-0}" \
        "${cov:-0}" "$before" "$after" "$crashes" | tee -a "$here/runs.jsonl"
    tail -5 "$log"
    rm -f "$log" "$log.time"
    ;;
minimize)
    target="$2"
    out="$(mktemp -d)"
    FUZZ_TARGET="$target" "$bin" -merge=1 -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
        "$out" "$here/corpus/$target" >/dev/null 2>&1
    # Keep the seeds by name; the rest becomes the merged set (libFuzzer names its files by
    # the SHA-1 of their bytes, so a seed's copy is known by its hash).
    seeds=$(cd "$here/corpus/$target" && sha1sum seed-* | cut -d' ' -f1)
    find "$here/corpus/$target" -type f ! -name 'seed-*' -delete
    for f in "$out"/*; do
        grep -qx "$(basename "$f")" <<<"$seeds" || cp "$f" "$here/corpus/$target/"
    done
    rm -rf "$out"
    echo "$target: $(ls "$here/corpus/$target" | wc -l) inputs"
    ;;
summary)
    python3 - "$here/runs.jsonl" <<'PY'
import json, sys
tot = {}
for line in open(sys.argv[1]):
    r = json.loads(line)
    t = tot.setdefault(r["target"], [0.0, 0, 0, 0])
    t[0] += r["cpu_s"] or 0.0
    t[1] += 1
    t[2] += r["execs"]
    t[3] += r.get("new_artifacts", r.get("artifacts", 0))
print("| target | CPU min | runs | executions | crashes |")
print("|---|---|---|---|---|")
for name, (cpu, runs, execs, crashes) in sorted(tot.items()):
    print(f"| {name} | {cpu / 60:.1f} | {runs} | {execs:,} | {crashes} |")
PY
    ;;
replay)
    cargo test -p d3former-fuzz
    ;;
*)
    sed -n '2,14p' "$0"
    exit 2
    ;;
esac
