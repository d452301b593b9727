# Shared by up.sh and down.sh: the namespaces, their addresses and where state lives.
#
#   th-master (10.77.1.2) ── veth ── th-wan (10.77.1.1 | 10.77.2.1) ── veth ── th-slave (10.77.2.2)
#
# th-wan does not forward packets: the only way across is the impairment relay running in it
# (master-side address 10.77.1.1 → slave-side 10.77.2.2), or with netem the kernel itself.
TH_PREFIX=${TH_PREFIX:-th}
TH_MASTER_NS=$TH_PREFIX-master
TH_WAN_NS=$TH_PREFIX-wan
TH_SLAVE_NS=$TH_PREFIX-slave
TH_MASTER_IP=10.77.1.2
TH_WAN_MASTER_IP=10.77.1.1
TH_WAN_SLAVE_IP=10.77.2.1
TH_SLAVE_IP=10.77.2.2
TH_STATE=${TH_STATE:-/run/telehaptic-netem-$TH_PREFIX}

die() { echo "netem: $*" >&2; exit 1; }
