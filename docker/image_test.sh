#!/usr/bin/env bash
# make image-test: build the PyPI image (docker/Dockerfile, PYPI=true path) with podman and run
# the rig's graph in it for real: plant, controller and experiment in three containers on the
# host network, a 2-trial design into a bind-mounted results folder, then `colcon test` inside
# the image. Prints the build time, the image size and each node's time to "up".
#   bash docker/image_test.sh        (as root: installs podman with apt when it is missing)
#   bash docker/image_test.sh --broken-image
#       the graph on a thin image FROM the tested one less the package pneu_contract: proves that
#       a broken image fails the target (exit 1) with the container's own traceback on stderr;
#       needs the image (make image-test), takes about 10 s, removes its image again
#   bash docker/image_test.sh --realtime-options
#       prints the podman run options that let a node take SCHED_FIFO here, one a line
#       (bench/bench_container.py starts its plant and controller with them)
# Caches outside the clone (CI runs in a fresh clone on the same machine), in PNEU_IMAGE_CACHE
# (default /var/cache/pneu-rig): the debootstrap base's root file system and the wheelhouse of
# requirements.lock (pip on the host: pip inside a build fails certificate checks here).
# Exit status: 0 when every check passed, 1 with the failing check (and the container's own
# output) otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."

CACHE=${PNEU_IMAGE_CACHE:-/var/cache/pneu-rig}
IMAGE=localhost/pneu-rig:pypi
BROKEN=localhost/pneu-rig:broken-$$
BASE=localhost/bookworm-min
PYTHON=${PYTHON:-python3.11}
# A ROS domain of its own (conftest.py's sessions take 100-199 and 200-232 per test), UDP only
# with the static peer 127.0.0.1: the graph cannot meet another graph on this machine.
DOMAIN=${PNEU_IMAGE_DOMAIN:-99}
RUN_ID=pneu-image-test-$$
WORK=$(mktemp -d /tmp/pneu-image-test.XXXXXX)
DURATION=2.0  # [s] per trial

log() { printf 'image-test: %s\n' "$*"; }
fail() { printf 'image-test: FAILED: %s\n' "$*" >&2; exit 1; }

containers() { podman ps -aq --filter "label=pneu-image-test=$RUN_ID"; }
cleanup() {
    local ids
    ids=$(containers 2>/dev/null || true)
    if [[ -n $ids ]]; then
        # shellcheck disable=SC2086
        podman rm -f -t 5 $ids > /dev/null 2>&1 || true
    fi
    if podman image exists "$BROKEN" 2>/dev/null; then
        podman rmi -f "$BROKEN" > /dev/null 2>&1 || true
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

ensure_engine() {
    if command -v podman > /dev/null && command -v runc > /dev/null; then
        return
    fi
    if [[ $(id -u) != 0 ]] || ! command -v apt-get > /dev/null; then
        fail 'needs podman and runc: apt-get install podman runc debootstrap fuse-overlayfs uidmap'
    fi
    log 'installing podman (apt)'
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends podman runc \
        debootstrap fuse-overlayfs slirp4netns uidmap catatonit > "$WORK/apt.log" 2>&1 \
        || { cat "$WORK/apt.log" >&2; fail 'apt-get install podman'; }
}

# podman with the options this host needs (issue 20): runc (crun refuses hybrid cgroups).
pm() { podman --runtime runc "$@"; }

debian_mirror() {
    # The machine's own Debian mirror, from its apt sources (deb822 or one-line format).
    local uri
    uri=$(grep -hoE '^URIs: *\S+' /etc/apt/sources.list.d/*.sources 2>/dev/null \
        | grep -v security | head -1 | awk '{print $2}')
    [[ -n $uri ]] || uri=$(grep -hoE '^deb +\S+' /etc/apt/sources.list 2>/dev/null \
        | grep -v security | head -1 | awk '{print $2}')
    echo "${uri:-http://deb.debian.org/debian}"
}

ensure_base() {
    if pm image exists "$BASE"; then
        return
    fi
    local tarball=$CACHE/bookworm-min.tar
    if [[ ! -s $tarball ]]; then
        command -v debootstrap > /dev/null || fail 'needs debootstrap (apt-get install debootstrap)'
        log "debootstrap bookworm from $(debian_mirror) (cold cache, about a minute)"
        mkdir -p "$CACHE"
        local rootfs=$WORK/rootfs
        debootstrap --variant=minbase bookworm "$rootfs" "$(debian_mirror)" \
            > "$WORK/debootstrap.log" 2>&1 \
            || { tail -20 "$WORK/debootstrap.log" >&2; fail 'debootstrap'; }
        # Without the downloaded packages and lists (half the size; a build runs apt-get update).
        tar -C "$rootfs" --exclude "./var/cache/apt/archives/*.deb" \
            --exclude "./var/lib/apt/lists/*" -cf "$tarball.tmp" . && mv "$tarball.tmp" "$tarball"
        rm -rf "$rootfs"
    fi
    pm import --quiet "$tarball" "$BASE" > /dev/null
}

ensure_wheelhouse() {
    # One folder per lock: the lock's wheels and the lock itself (the build installs exactly it).
    local key
    key=$(sha256sum requirements.lock | cut -c1-16)
    WHEELHOUSE=$CACHE/wheels-$key
    if [[ ! -f $WHEELHOUSE/requirements.lock ]]; then
        log "pip wheel requirements.lock into $WHEELHOUSE"
        mkdir -p "$WHEELHOUSE.tmp"
        # pip wheel: the lock's wheels as they are, and a wheel built here for an sdist (empy).
        "$PYTHON" -m pip wheel --no-deps --wheel-dir "$WHEELHOUSE.tmp" -r requirements.lock \
            > "$WORK/pip.log" 2>&1 || { tail -20 "$WORK/pip.log" >&2; fail 'pip wheel of the lock'; }
        cp requirements.lock "$WHEELHOUSE.tmp/"
        rm -rf "$WHEELHOUSE" && mv "$WHEELHOUSE.tmp" "$WHEELHOUSE"
    fi
}

build_image() {
    local start=$SECONDS previous
    previous=$(pm image inspect -f '{{.Id}}' "$IMAGE" 2>/dev/null || true)
    # --format docker: the OCI format has no SHELL, and the RUN steps need bash.
    pm build --format docker --file docker/Dockerfile --build-arg DEPS=pypi \
        --build-arg "PYPI_BASE=$BASE" \
        --build-context "wheelhouse=$WHEELHOUSE" --ulimit "nofile=$NOFILE:$NOFILE" \
        --ulimit nproc=32768:32768 --tag "$IMAGE" . > "$WORK/build.log" 2>&1 \
        || { tail -40 "$WORK/build.log" >&2; fail 'podman build (its output above)'; }
    BUILD_TIME=$((SECONDS - start))
    # The image this build replaced, now untagged (1.5 GB): else every run leaves one behind.
    if [[ -n $previous && $previous != $(pm image inspect -f '{{.Id}}' "$IMAGE") ]]; then
        pm rmi "$previous" > /dev/null 2>&1 || true
    fi
}

# The tested image less a package of the rig's own: the plant's import of it fails in the
# container, as a module missing from a broken build would.
build_broken_image() {
    pm image exists "$IMAGE" || fail "no image $IMAGE to break: run make image-test first"
    printf 'FROM %s\nRUN rm -r %s\n' "$IMAGE" \
        '/ws/install/pneu_contract/lib/python3*/site-packages/pneu_contract' \
        > "$WORK/Containerfile.broken"
    pm build --format docker --file "$WORK/Containerfile.broken" \
        --ulimit "nofile=$NOFILE:$NOFILE" --ulimit nproc=32768:32768 --tag "$BROKEN" "$WORK" \
        > "$WORK/broken.log" 2>&1 \
        || { cat "$WORK/broken.log" >&2; fail 'building the broken image'; }
    log "broken image $BROKEN (without pneu_contract), run $RUN_ID: the graph must fail"
    IMAGE=$BROKEN
}

# podman run on the host network with this test's label, ulimits, domain and transport.
run_node() {
    local name=$1
    shift
    pm run --detach --name "$RUN_ID-$name" --label "pneu-image-test=$RUN_ID" --network host \
        --init --ulimit "nofile=$NOFILE:$NOFILE" --ulimit nproc=32768:32768 \
        --env "ROS_DOMAIN_ID=$DOMAIN" --env FASTDDS_BUILTIN_TRANSPORTS=UDPv4 \
        --env ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET --env ROS_STATIC_PEERS=127.0.0.1 \
        --env NUMBA_DEBUG_CACHE=1 --env PYTHONUNBUFFERED=1 --env TINI_KILL_PROCESS_GROUP=1 \
        "$@" > /dev/null \
        || fail "podman run $name (its error above)"
}

# The options that let a container's nodes take SCHED_FIFO: compose's rtprio, and where the
# host has cgroup v1 with RT group scheduling (as here) a real-time budget for the container's
# cgroup (else sched_setscheduler fails with EPERM). A cgroup's budget must fit in its parent's,
# and podman's parent cgroup has none: it gets 2 x 400 ms of each second, the plant's and the
# controller's (the Docker daemon's --cpu-rt-runtime does the same).
RT_PARENT=/sys/fs/cgroup/cpu/libpod_parent/cpu.rt_runtime_us
# Where the host's hard RLIMIT_RTPRIO is 0 and the engine may not raise it (no CAP_SYS_RESOURCE,
# as in this sandbox: runc fails with "error setting rlimit type 14"), the nodes run as root with
# CAP_SYS_NICE instead: compose's other way (cap_add: [SYS_NICE]).
realtime_options() {
    REALTIME=(--ulimit rtprio=90:90)
    if ! pm run --rm --network none "${REALTIME[@]}" "$IMAGE" true > /dev/null 2>&1; then
        log "--ulimit rtprio=90 not permitted here (host hard limit $(ulimit -Hr)): nodes as" \
            'root with --cap-add SYS_NICE'
        REALTIME=(--user root --cap-add SYS_NICE)
    fi
    [[ -f /sys/fs/cgroup/cpu/cpu.rt_runtime_us ]] || return 0
    mkdir -p "$(dirname "$RT_PARENT")"
    if (($(cat "$RT_PARENT") < 800000)); then
        echo 800000 > "$RT_PARENT" || fail "cannot give $RT_PARENT a real-time budget"
    fi
    REALTIME+=(--cpu-rt-runtime 400000)
}

# Seconds from $2 (epoch seconds) until the container's log first says "$3".
time_to() {
    local name=$1 started=$2 needle=$3 deadline=$((SECONDS + 120)) stamp
    while ((SECONDS < deadline)); do
        stamp=$(pm logs "$RUN_ID-$name" 2>&1 | grep -m1 -F "$needle" \
            | grep -oE '\[[0-9]{10}\.[0-9]+\]' | tr -d '[]' || true)
        if [[ -n $stamp ]]; then
            awk -v a="$stamp" -v b="$started" 'BEGIN {printf "%.1f", a - b}'
            return
        fi
        [[ $(pm inspect -f '{{.State.Running}}' "$RUN_ID-$name") == true ]] \
            || { pm logs "$RUN_ID-$name" >&2; fail "$name exited before '$needle'"; }
        sleep 0.2
    done
    pm logs "$RUN_ID-$name" >&2
    fail "$name: no '$needle' within 120 s"
}

# The services' commands of docker/compose.yaml, as "SERVICE WORD" lines, read by the image's
# Python (PyYAML is in the lock): the test starts exactly what compose starts.
read_compose() {
    pm run --rm --network none --volume "$PWD/docker/compose.yaml:/tmp/compose.yaml:ro" \
        --ulimit "nofile=$NOFILE:$NOFILE" --ulimit nproc=32768:32768 "$IMAGE" python3 -c '
import yaml
for name, service in yaml.safe_load(open("/tmp/compose.yaml"))["services"].items():
    print("\n".join(f"{name} {word}" for word in service["command"]))' > "$WORK/compose.txt" \
        || fail 'reading docker/compose.yaml in the image (above)'
}

compose_command() { awk -v s="$1" '$1 == s {sub(/^[^ ]+ /, ""); print}' "$WORK/compose.txt"; }

run_graph() {
    local results=$WORK/results t0
    mkdir -p "$results"
    printf 'trial,m,Ps,d\n1,3.0,0.6,0.025\n2,10.0,0.4,0.05\n' > "$results/design.csv"
    chown -R 1000:1000 "$results"  # the image's user `rig`
    read_compose
    local -a plant controller experiment
    mapfile -t plant < <(compose_command plant)
    mapfile -t controller < <(compose_command controller)
    mapfile -t experiment < <(compose_command experiment)
    t0=$(date +%s.%N)
    run_node plant "$IMAGE" "${plant[@]}"
    PLANT_UP=$(time_to plant "$t0" 'plant up')
    t0=$(date +%s.%N)
    run_node controller "$IMAGE" "${controller[@]}"
    CONTROLLER_UP=$(time_to controller "$t0" 'controller up')
    # The 2-trial design instead of compose's 27 (the last -p of a parameter wins); no analysis:
    # 2 runs cannot fit the design's model.
    t0=$(date +%s.%N)
    run_node experiment --volume "$results:/results" "$IMAGE" "${experiment[@]}" \
        -p design:=/results/design.csv -p "duration:=$DURATION" -p analyze:=false
    EXPERIMENT_UP=$(time_to experiment "$t0" 'experiment up')
    local status
    # A bound on the wait: a hung experiment fails the test, never hangs CI (2 trials take
    # well under a minute).
    status=$(timeout 600 podman --runtime runc wait "$RUN_ID-experiment" || echo 'nothing: still running after 600 s')
    for node in plant controller experiment; do
        pm logs "$RUN_ID-$node" > "$WORK/$node.log" 2>&1
    done
    pm rm -f -t 5 "$RUN_ID-plant" "$RUN_ID-controller" > /dev/null
    if [[ $status != 0 ]]; then
        tail -n 15 "$WORK"/{plant,controller}.log >&2
        cat "$WORK/experiment.log" >&2
        fail "experiment exited $status"
    fi
    check_graph "$results"
}

check_graph() {
    local results=$1
    pm run --rm --label "pneu-image-test=$RUN_ID" --network none --volume "$results:/results" \
        --volume "$PWD/docker/check_run.py:/tmp/check_run.py:ro" \
        --ulimit "nofile=$NOFILE:$NOFILE" --ulimit nproc=32768:32768 "$IMAGE" \
        python3 /tmp/check_run.py /results 2 \
        || fail 'the results of the 2-trial graph (above)'
    # NUMBA_DEBUG_CACHE=1: numba prints "data loaded" for a cache hit, "data saved" after a
    # compile (to stdout: PYTHONUNBUFFERED=1, or the lines wait in a buffer).
    for node in plant controller; do
        grep -q '\[cache\] data loaded' "$WORK/$node.log" \
            || { cat "$WORK/$node.log" >&2; fail "$node: no numba cache hit in its log"; }
        if grep '\[cache\] data saved' "$WORK/$node.log" >&2; then
            fail "$node compiled at start-up: the image's numba cache missed"
        fi
    done
}

# SCHED_FIFO and the core reach the node: compose's plant with the real-time options, alone (in
# the graph, the cgroup's real-time budget stalled the lockstep plant for more than 0.5 s). The
# plant's log says what it got; the host's /proc says the same of the node's process (a
# container's processes are host processes: the node is the child of the container's init).
check_realtime() {
    realtime_options
    local -a plant
    mapfile -t plant < <(compose_command plant)
    run_node rt-plant "${REALTIME[@]}" --cpuset-cpus 1 "$IMAGE" "${plant[@]}"
    time_to rt-plant "$(date +%s)" 'plant up' > /dev/null
    local init pid cpus policy
    init=$(pm inspect -f '{{.State.Pid}}' "$RUN_ID-rt-plant" || true)
    pid=$(awk '{print $1}' "/proc/$init/task/$init/children" 2> /dev/null || true)
    if [[ -z $pid || ! -d /proc/$pid ]]; then
        pm logs "$RUN_ID-rt-plant" >&2 || true
        fail 'plant: no node process in its container (its log above)'
    fi
    cpus=$(awk '$1 == "Cpus_allowed_list:" {print $2}' "/proc/$pid/status" || true)
    policy=$(chrt -p "$pid" 2> /dev/null | awk -F': ' '/policy/ {print $2}' || true)
    pm logs "$RUN_ID-rt-plant" > "$WORK/rt-plant.log" 2>&1
    pm rm -f -t 5 "$RUN_ID-rt-plant" > /dev/null
    grep -q 'SCHED_FIFO priority 10' "$WORK/rt-plant.log" \
        || { cat "$WORK/rt-plant.log" >&2; fail 'plant: no SCHED_FIFO in the container'; }
    [[ $policy == SCHED_FIFO ]] || fail "plant: its process $pid has $policy, not SCHED_FIFO"
    [[ $cpus == 1 ]] || fail "--cpuset-cpus 1 gave the plant's process $pid the cores $cpus"
    log "plant with ${REALTIME[*]} --cpuset-cpus 1:" \
        "$(grep -m1 -o 'scheduling: .*' "$WORK/rt-plant.log"); its process: $policy on core $cpus"
}

# Every package's own tests as colcon runs them, less those marked slow (whole designs, the
# stiff-solver references): make test runs those on the host, and CI's time is bounded.
colcon_test() {
    pm run --rm --label "pneu-image-test=$RUN_ID" --network host --user rig \
        --ulimit "nofile=$NOFILE:$NOFILE" --ulimit nproc=32768:32768 \
        --env "ROS_DOMAIN_ID=$((DOMAIN - 1))" --env FASTDDS_BUILTIN_TRANSPORTS=UDPv4 \
        --env ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET --env ROS_STATIC_PEERS=127.0.0.1 \
        "$IMAGE" bash -c 'cd /ws && colcon test --event-handlers console_direct- \
            --pytest-args -m "not slow" \
            > /tmp/colcon.log 2>&1 || { tail -30 /tmp/colcon.log; exit 1; }
            # colcon test exits 0 whatever the tests did: test-result says how they went.
            colcon test-result --all --verbose > /tmp/result.log; status=$?
            tail -40 /tmp/result.log; exit $status' \
        || fail 'colcon test in the image (above)'
}

full() {
    ensure_engine
    ensure_base
    ensure_wheelhouse
    build_image
    log "image $IMAGE built in $BUILD_TIME s, $(pm image inspect -f '{{.Size}}' "$IMAGE" \
        | awk '{printf "%.0f MB", $1 / 1e6}')"
    run_graph
    check_realtime
    log "time to up: plant $PLANT_UP s, controller $CONTROLLER_UP s, experiment $EXPERIMENT_UP s"
    local start=$SECONDS
    colcon_test
    log "colcon test in the image: $((SECONDS - start)) s"
    log 'passed'
}

main() {
    mkdir -p "$CACHE"
    NOFILE=$(ulimit -Hn)
    case ${1:-} in
        '') full ;;
        --broken-image)
            build_broken_image
            run_graph
            fail 'the graph ran on the broken image'
            ;;
        --realtime-options)
            pm image exists "$IMAGE" || fail "no image $IMAGE: run make image-test first"
            realtime_options >&2
            printf '%s\n' "${REALTIME[@]}"
            ;;
        *)
            echo "image_test.sh: option $1 unknown; use none, --broken-image or" \
                '--realtime-options' >&2
            exit 2
            ;;
    esac
}

main "$@"
