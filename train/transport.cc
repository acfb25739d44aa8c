#include "train/transport.h"

#include <arpa/inet.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

namespace rdvo::train {
namespace {

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// "0100007F:1F90" (IPv4, the kernel's little-endian hex) or 32 hex digits of IPv6 (four little-endian
// 32-bit words) + ":port" -> "127.0.0.1:8080" / "[::1]:8080".
std::string DecodeAddress(const std::string& hex, bool ipv6) {
  const auto colon = hex.find(':');
  if (colon == std::string::npos) throw std::runtime_error("address without port: " + hex);
  const std::string ip = hex.substr(0, colon);
  const unsigned long port = std::stoul(hex.substr(colon + 1), nullptr, 16);
  char text[INET6_ADDRSTRLEN] = {};
  if (!ipv6) {
    if (ip.size() != 8) throw std::runtime_error("bad IPv4 field " + hex);
    const uint32_t raw = static_cast<uint32_t>(std::stoul(ip, nullptr, 16));
    std::snprintf(text, sizeof(text), "%u.%u.%u.%u", raw & 255, (raw >> 8) & 255, (raw >> 16) & 255, raw >> 24);
    return std::string(text) + ":" + std::to_string(port);
  }
  if (ip.size() != 32) throw std::runtime_error("bad IPv6 field " + hex);
  unsigned char bytes[16];
  for (int w = 0; w < 4; ++w) {
    const uint32_t word = static_cast<uint32_t>(std::stoul(ip.substr(8 * w, 8), nullptr, 16));
    for (int b = 0; b < 4; ++b) bytes[4 * w + b] = static_cast<unsigned char>((word >> (8 * b)) & 255);
  }
  inet_ntop(AF_INET6, bytes, text, sizeof(text));
  return "[" + std::string(text) + "]:" + std::to_string(port);
}

std::string OwnNetworkNamespace() {
  std::error_code ec;
  const auto target = std::filesystem::read_symlink("/proc/self/ns/net", ec);
  return ec ? "unknown" : target.string();
}

}  // namespace

std::vector<TcpSocketRow> ParseProcNetTcp(const std::string& text, bool ipv6) {
  std::vector<TcpSocketRow> rows;
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);  // header
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    std::istringstream f(line);
    std::string slot, local, remote, state, queues, timer, retransmits, uid, timeout;
    uint64_t inode = 0;
    if (!(f >> slot >> local >> remote >> state >> queues >> timer >> retransmits >> uid >> timeout >> inode))
      throw std::runtime_error("/proc/net/tcp" + std::string(ipv6 ? "6" : "") + " line " + std::to_string(number) +
                               ": cannot read '" + line + "'");
    try {
      rows.push_back({DecodeAddress(local, ipv6), DecodeAddress(remote, ipv6),
                      static_cast<int>(std::stoul(state, nullptr, 16)), inode});
    } catch (const std::exception& e) {
      throw std::runtime_error("/proc/net/tcp" + std::string(ipv6 ? "6" : "") + " line " + std::to_string(number) +
                               ": " + e.what());
    }
  }
  return rows;
}

std::vector<TcpConnection> OwnTcpConnections() {
  namespace fs = std::filesystem;
  std::set<uint64_t> sockets;
  for (const auto& fd : fs::directory_iterator("/proc/self/fd")) {
    std::error_code ec;
    const std::string target = fs::read_symlink(fd.path(), ec).string();
    if (!ec && target.rfind("socket:[", 0) == 0) sockets.insert(std::stoull(target.substr(8)));
  }
  std::vector<TcpConnection> out;
  for (const bool ipv6 : {false, true}) {
    const std::string path = ipv6 ? "/proc/self/net/tcp6" : "/proc/self/net/tcp";
    if (ipv6 && !fs::exists(path)) continue;  // kernel without IPv6
    for (const auto& row : ParseProcNetTcp(ReadFile(path), ipv6))
      if (row.state == 1 && sockets.count(row.inode)) out.emplace_back(row.local, row.remote);
  }
  return out;
}

std::vector<std::string> MpiSharedMemorySegments() {
  std::istringstream maps(ReadFile("/proc/self/maps"));
  std::set<std::string> files;
  for (std::string line; std::getline(maps, line);) {
    std::istringstream f(line);
    std::string range, perms, offset, device, inode, path;
    if (!(f >> range >> perms >> offset >> device >> inode) || perms.size() < 4 || perms[3] != 's') continue;
    std::getline(f >> std::ws, path);
    const std::string name = std::filesystem::path(path).filename().string();
    if (name.rfind("vader_segment.", 0) == 0 || name.rfind("sm_segment.", 0) == 0) files.insert(path);
  }
  return {files.begin(), files.end()};
}

bool Ipv4InSubnet(const std::string& address, const std::string& cidr) {
  auto parse = [](const std::string& ip, uint32_t* out) {
    in_addr a{};
    if (inet_pton(AF_INET, ip.c_str(), &a) != 1) return false;
    *out = ntohl(a.s_addr);
    return true;
  };
  const auto slash = cidr.find('/');
  uint32_t net = 0;
  int bits = -1;
  if (slash != std::string::npos) {
    try {
      bits = std::stoi(cidr.substr(slash + 1));
    } catch (const std::exception&) {
      bits = -1;
    }
  }
  if (slash == std::string::npos || bits < 0 || bits > 32 || !parse(cidr.substr(0, slash), &net))
    throw std::invalid_argument("subnet '" + cidr + "' is not of the form a.b.c.d/len");
  uint32_t ip = 0;
  if (!parse(address.substr(0, address.rfind(':')), &ip)) return false;
  const uint32_t mask = bits == 0 ? 0 : ~uint32_t{0} << (32 - bits);
  return (ip & mask) == (net & mask);
}

std::string TransportObservation::Describe() const {
  std::ostringstream s;
  s << ranks_with_tcp_peer << " rank(s) with a TCP connection to another rank, " << ranks_with_shared_memory
    << " mapping a shared-memory transport segment";
  for (const auto& [peer, c] : tcp_to_ranks) s << "; tcp " << c.first << " -> " << c.second << " (rank " << peer << ")";
  for (const auto& seg : shared_memory_segments) s << "; shm " << seg;
  s << "; network namespaces:";
  for (const auto& ns : network_namespaces) s << " " << ns;
  return s.str();
}

TransportObservation ObserveTransport(const Communicator& comm) {
  TransportObservation o;
  const std::vector<TcpConnection> mine = OwnTcpConnections();
  o.shared_memory_segments = MpiSharedMemorySegments();
  // Every rank's view, one rank's broadcast at a time: "ns\nshm-count\nlocal remote\n...".
  std::ostringstream text;
  text << OwnNetworkNamespace() << "\n" << o.shared_memory_segments.size() << "\n";
  for (const auto& c : mine) text << c.first << " " << c.second << "\n";
  std::vector<std::set<TcpConnection>> connections(comm.world());
  for (int root = 0; root < comm.world(); ++root) {
    std::string view = root == comm.rank() ? text.str() : std::string();
    comm.BroadcastString(view, root);
    std::istringstream in(view);
    std::string ns, local, remote;
    size_t segments = 0;
    in >> ns >> segments;
    o.network_namespaces.push_back(ns);
    if (segments > 0) ++o.ranks_with_shared_memory;
    while (in >> local >> remote) connections[root].insert({local, remote});
  }
  for (int r = 0; r < comm.world(); ++r) {
    bool has_peer = false;
    for (const auto& c : connections[r])
      for (int peer = 0; peer < comm.world(); ++peer) {
        if (peer == r || !connections[peer].count({c.second, c.first})) continue;
        has_peer = true;
        if (r == comm.rank()) o.tcp_to_ranks.push_back({peer, c});
      }
    if (has_peer) ++o.ranks_with_tcp_peer;
  }
  return o;
}

std::string ToString(MpiTransport transport) { return transport == MpiTransport::kTcp ? "tcp" : "shm"; }

std::vector<std::string> MpirunTransportArgs(MpiTransport transport, const std::string& tcp_subnet) {
  if (transport == MpiTransport::kSharedMemory) return {"--mca", "pml", "ob1", "--mca", "btl", "vader,self"};
  return {"--mca", "pml", "ob1", "--mca", "btl", "tcp,self", "--mca", "btl_tcp_if_include", tcp_subnet};
}

}  // namespace rdvo::train
