#!/bin/sh
# Launch agent of the network-namespace MPI test (train/trainer_netns_test.cc), in place of ssh: Open MPI's
# rsh launcher runs `AGENT HOST COMMAND...` to start its daemon on HOST; here every host is a network
# namespace, and the command runs there through a shell, as ssh would run it on a remote machine.
host=$1
shift
exec ip netns exec "$host" /bin/sh -c "$*"
