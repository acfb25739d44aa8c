// Which transport carries MPI traffic between the ranks of a job, seen from inside a rank (Linux /proc):
// rank-to-rank TCP connections (Open MPI's btl/tcp: what ranks on different machines use) and the
// segments of the on-node shared-memory transport (btl/vader). The transport entries of the trainer's
// MPI test (train/CMakeLists.txt: shm, TCP over loopback, TCP between network namespaces) assert with it
// that the transport they asked for is the one that ran; `rdvo bench scaling` labels its measurements
// with it. Also the mpirun arguments that select each transport.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "train/comm.h"

namespace rdvo::train {

// One row of /proc/net/tcp or /proc/net/tcp6.
struct TcpSocketRow {
  std::string local, remote;  // "a.b.c.d:port" or "[v6]:port"
  int state = 0;              // kernel TCP state (1 = ESTABLISHED, 10 = LISTEN)
  uint64_t inode = 0;
};
// Parses the text of /proc/net/tcp (ipv6 = false) or /proc/net/tcp6 (header line skipped). Throws
// std::runtime_error naming the line for a row it cannot read.
std::vector<TcpSocketRow> ParseProcNetTcp(const std::string& text, bool ipv6);

// An established TCP connection of this process: (local, remote) addresses.
using TcpConnection = std::pair<std::string, std::string>;
// This process's established TCP connections in its own network namespace: the socket inodes of
// /proc/self/fd matched against /proc/self/net/tcp and tcp6. Throws std::runtime_error when /proc
// cannot be read.
std::vector<TcpConnection> OwnTcpConnections();
// The files of this process's shared mappings (/proc/self/maps) that are MPI shared-memory transport
// segments: Open MPI 4's btl/vader ("vader_segment.*") or Open MPI 5's btl/sm ("sm_segment.*").
std::vector<std::string> MpiSharedMemorySegments();

// True when the IPv4 address of `address` ("a.b.c.d:port") lies in `cidr` ("a.b.c.d/len"). Throws
// std::invalid_argument for a malformed cidr; false for IPv6 or malformed addresses.
bool Ipv4InSubnet(const std::string& address, const std::string& cidr);

struct TransportObservation {
  // This rank's TCP connections to other ranks of the job: (peer rank, connection), where the peer
  // holds the mirror image (remote, local) of the connection among its own.
  std::vector<std::pair<int, TcpConnection>> tcp_to_ranks;
  int ranks_with_tcp_peer = 0;            // ranks of the job with at least one such connection
  int ranks_with_shared_memory = 0;       // ranks of the job mapping a shared-memory transport segment
  std::vector<std::string> shared_memory_segments;  // this rank's
  std::vector<std::string> network_namespaces;      // every rank's /proc/self/ns/net ("net:[inode]")
  std::string Describe() const;  // one line
};
// Collective: every rank calls it, after at least one collective that moved data between every pair
// of ranks (Open MPI's btl/tcp connects to a peer on the first message to it).
TransportObservation ObserveTransport(const Communicator& comm);

enum class MpiTransport { kSharedMemory, kTcp };
std::string ToString(MpiTransport transport);  // "shm" | "tcp"
// Open MPI mpirun arguments that select `transport` under the ob1 PML, so neither UCX (pml/ucx) nor
// libfabric (pml/cm with mtl/ofi, btl/ofi) is used:
//   kSharedMemory: --mca pml ob1 --mca btl vader,self
//   kTcp:          --mca pml ob1 --mca btl tcp,self --mca btl_tcp_if_include <tcp_subnet>
// The default subnet is loopback: TCP between ranks on one machine, the path ranks on different
// machines take.
std::vector<std::string> MpirunTransportArgs(MpiTransport transport, const std::string& tcp_subnet = "127.0.0.1/8");

}  // namespace rdvo::train
