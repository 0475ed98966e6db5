#!/usr/bin/env bash
# End-to-end cost of putting a stage on another host: the learned pipeline on a generated
# 3DMatch-layout set, once on one host and once with `fedl` (then `backbone` and `fedl`)
# on a second "host" (a network namespace with its own /dev/shm and TMPDIR, linked by a
# veth pair; Zenoh over TCP). Both hosts share this machine's cores, so what differs is the
# link: a copy out of shared memory, TCP, a copy in. Prints each run's stage table.
#
#   sudo benches/hosts_overhead.sh [BINARY] [SCRATCH]
set -euo pipefail
bin="${1:-$(dirname "$0")/../target/release/d3former}"
bin="$(realpath "$bin")"
work="${2:-$(mktemp -d)}"
mkdir -p "$work/ta" "$work/tb"
tag=$$
a="d3fbencha$tag" b="d3fbenchb$tag"
cleanup() {
    [ -n "${node:-}" ] && kill "$node" 2>/dev/null || true
    ip netns del "$a" 2>/dev/null || true
    ip netns del "$b" 2>/dev/null || true
}
trap cleanup EXIT
ip netns add "$a"; ip netns add "$b"
ip link add "va$tag" netns "$a" type veth peer name "vb$tag" netns "$b"
ip -n "$a" addr add 10.78.0.1/24 dev "va$tag"; ip -n "$a" link set "va$tag" up; ip -n "$a" link set lo up
ip -n "$b" addr add 10.78.0.2/24 dev "vb$tag"; ip -n "$b" link set "vb$tag" up; ip -n "$b" link set lo up
host() { # host NS TMP ARGS...: d3former ARGS in that namespace with a fresh /dev/shm
    local ns="$1" tmp="$2"; shift 2
    TMPDIR="$tmp" ip netns exec "$ns" unshare --mount --propagation private \
        sh -c 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm && exec "$@"' sh "$bin" "$@"
}
[ -d "$work/synth/3dmatch" ] || "$bin" synth indoor --out "$work/synth" --scenes 2 --fragments-per-scene 4 --seed 3 >/dev/null
# exec: $! is then the node itself (ip netns exec, unshare and sh exec each other).
(TMPDIR="$work/tb" exec ip netns exec "$b" unshare --mount --propagation private \
    sh -c 'mount -t tmpfs -o mode=1777 tmpfs /dev/shm && exec "$@"' sh "$bin" \
    node --name b --connect tcp/10.78.0.1:7447 >"$work/node.log" 2>&1) &
node=$!
for placed in none fedl backbone,fedl backbone,fedl,rkdl; do
    {
        echo 'method = "learned"'; echo 'estimator = "lgr"'; echo 'host = "a"'
        echo '[link]'; echo 'listen = ["tcp/10.78.0.1:7447"]'
        if [ "$placed" != none ]; then
            for s in ${placed//,/ }; do echo "[stages.$s]"; echo 'host = "b"'; done
        fi
    } >"$work/$placed.toml"
    echo "== stages on host b: $placed"
    host "$a" "$work/ta" launch "$work/$placed.toml" --input "$work/synth/3dmatch" \
        --output "$work/out-$placed" --force --no-progress 2>&1 |
        grep -E "pairs in|stage |^(backbone|fedl|link|rkdl|pose|end_to_end)|^ +(link|corr|clouds|pairs|backbone|fedl)"
done
