# Sourced by the pipelines in scripts/: run_lanes NAME DIR FN... runs each shell function FN in
# the background (its own process group, output appended to DIR/FN.log), waits for all, and on a
# failure names the lane and prints the end of its log; returns non-zero if any failed.
# Interrupting the caller (Ctrl-C, TERM, HUP) stops every lane and what it runs and waits for
# them: a rerun then resumes cleanly instead of racing a lane left behind.
run_lanes() {
  local name=$1 dir=$2 fn status=0
  shift 2
  local -A pids=()
  trap 'for p in "${pids[@]}"; do kill -TERM -- -"$p" 2>/dev/null; done; wait; exit 130' \
    INT TERM HUP
  set -m  # each lane in its own process group, so that one kill reaches its children
  for fn in "$@"; do
    "$fn" >> "$dir/$fn.log" 2>&1 &
    pids[$fn]=$!
  done
  set +m
  for fn in "$@"; do
    if ! wait "${pids[$fn]}"; then
      echo "$name: $fn failed; the end of $dir/$fn.log:" >&2
      tail -n 20 "$dir/$fn.log" >&2
      status=1
    fi
  done
  trap - INT TERM HUP
  return $status
}
