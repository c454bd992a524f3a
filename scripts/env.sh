# Sourced by main.sh and test.sh: isolate this run's DDS traffic (its own domain, localhost
# discovery only: other ROS processes may run on the machine) and draw figures off-screen.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 5 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
