# Sourced by main.sh and test.sh: isolate this run's DDS traffic (its own domain, localhost
# discovery only: other ROS processes may run on the machine) and draw figures off-screen.
# The domain: the first of 5..94 (from a pid-derived start) whose lock file no other process
# holds, the same lock files as test/domains.py, held by this shell and what it runs (a pid
# alone collided when two runs shared the machine: a second graph in a domain is a second
# publisher of every topic). A ROS_DOMAIN_ID set by the caller is kept.
if [ -z "${ROS_DOMAIN_ID:-}" ] && command -v flock >/dev/null; then
  for _i in $(seq 0 89); do
    _d=$(( (($$ + _i) % 90) + 5 ))
    exec {_robot_hinf_domain_fd}>>"${TMPDIR:-/tmp}/robot_hinf_control_domain_${_d}.lock"
    if flock -n "$_robot_hinf_domain_fd"; then
      export ROS_DOMAIN_ID=$_d
      break
    fi
    exec {_robot_hinf_domain_fd}>&-
  done
  unset _i _d
fi
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 5 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
