# Step times for setup.sh and quickstart.sh (sourced): step_done NAME appends "NAME<TAB>seconds"
# (since the previous step ended) to $STEP_TIMES when it is set; step_line NAME START_MS writes
# the seconds since START_MS (date +%s%3N).
step_start=$(date +%s%3N)
step_line() {
  local now
  now=$(date +%s%3N)
  [ -z "${STEP_TIMES:-}" ] || printf '%s\t%d.%d\n' "$1" $(((now - $2) / 1000)) $(((now - $2) % 1000 / 100)) >>"$STEP_TIMES"
}
step_done() {
  step_line "$1" "$step_start"
  step_start=$(date +%s%3N)
}
