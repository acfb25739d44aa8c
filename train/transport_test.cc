// train/transport.h without MPI: the /proc/net/tcp parser, the subnet test, this process's own
// connections and the transports' mpirun arguments.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>

#include "train/transport.h"

namespace rdvo::train {
namespace {

// Rows as Linux prints them (captured from a 2-rank Open MPI run over btl/tcp on loopback).
const char* kTcp =
    "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode\n"
    "   1: 00000000:0401 00000000:0000 0A 00000000:00000000 00:00000000 00000000     0        0 22922 1 0 100 0 0 10 0\n"
    "  13: 0100007F:E191 0100007F:0400 01 00000000:00000000 00:00000000 00000000     0        0 22924 3 0 20 4 1 22 8\n"
    "  11: 0100007F:8C8D 0100007F:0401 06 00000000:00000000 03:0000176F 00000000     0        0 0 3 0\n";

TEST(Transport, ParsesProcNetTcp) {
  const auto rows = ParseProcNetTcp(kTcp, false);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].local, "0.0.0.0:1025");
  EXPECT_EQ(rows[0].state, 10);  // LISTEN
  EXPECT_EQ(rows[1].local, "127.0.0.1:57745");
  EXPECT_EQ(rows[1].remote, "127.0.0.1:1024");
  EXPECT_EQ(rows[1].state, 1);  // ESTABLISHED
  EXPECT_EQ(rows[1].inode, 22924u);
  EXPECT_EQ(rows[2].state, 6);  // TIME_WAIT
  EXPECT_THROW(ParseProcNetTcp(std::string(kTcp) + "  14: 0100007F\n", false), std::runtime_error);
}

TEST(Transport, ParsesProcNetTcp6) {
  const auto rows = ParseProcNetTcp(
      "  sl  local_address                         remote_address                        st tx_queue rx_queue tr "
      "tm->when retrnsmt   uid  timeout inode\n"
      "   0: 00000000000000000000000001000000:0016 00000000000000000000000000000000:0000 0A 00000000:00000000 "
      "00:00000000 00000000     0        0 3120 1 0 100 0 0 10 0\n"
      "   1: 0000000000000000FFFF00000100007F:0400 0000000000000000FFFF00000100007F:E191 01 00000000:00000000 "
      "00:00000000 00000000     0        0 4711 1 0 100 0 0 10 0\n",
      true);
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].local, "[::1]:22");
  EXPECT_EQ(rows[1].local, "[::ffff:127.0.0.1]:1024");
  EXPECT_EQ(rows[1].inode, 4711u);
}

TEST(Transport, Ipv4InSubnet) {
  EXPECT_TRUE(Ipv4InSubnet("10.213.4.9:1024", "10.213.4.8/30"));
  EXPECT_TRUE(Ipv4InSubnet("10.213.4.10:5", "10.213.4.8/30"));
  EXPECT_FALSE(Ipv4InSubnet("10.213.4.12:5", "10.213.4.8/30"));
  EXPECT_TRUE(Ipv4InSubnet("127.0.0.1:80", "127.0.0.1/8"));
  EXPECT_TRUE(Ipv4InSubnet("127.5.6.7:80", "127.0.0.1/8"));
  EXPECT_FALSE(Ipv4InSubnet("128.0.0.1:80", "127.0.0.1/8"));
  EXPECT_FALSE(Ipv4InSubnet("[::1]:80", "127.0.0.1/8"));
  EXPECT_THROW(Ipv4InSubnet("10.0.0.1:1", "10.0.0.0"), std::invalid_argument);
  EXPECT_THROW(Ipv4InSubnet("10.0.0.1:1", "10.0.0.0/33"), std::invalid_argument);
}

// A loopback connection this process opens itself shows up in OwnTcpConnections (both ends).
TEST(Transport, FindsItsOwnLoopbackConnection) {
  const int server = socket(AF_INET, SOCK_STREAM, 0), client = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(server, 0);
  ASSERT_GE(client, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(a);
  ASSERT_EQ(bind(server, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
  ASSERT_EQ(listen(server, 1), 0);
  ASSERT_EQ(getsockname(server, reinterpret_cast<sockaddr*>(&a), &len), 0);
  ASSERT_EQ(connect(client, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
  const int accepted = accept(server, nullptr, nullptr);
  ASSERT_GE(accepted, 0);
  const std::string port = std::to_string(ntohs(a.sin_port));
  const auto mine = OwnTcpConnections();
  const bool client_side = std::any_of(mine.begin(), mine.end(), [&](const TcpConnection& c) {
    return c.second == "127.0.0.1:" + port;
  });
  const bool server_side = std::any_of(mine.begin(), mine.end(), [&](const TcpConnection& c) {
    return c.first == "127.0.0.1:" + port;
  });
  EXPECT_TRUE(client_side && server_side) << mine.size() << " connections";
  for (int fd : {accepted, client, server}) close(fd);
  EXPECT_TRUE(MpiSharedMemorySegments().empty());  // no MPI here
}

TEST(Transport, MpirunArgumentsSelectOb1AndOneTransport) {
  const auto tcp = MpirunTransportArgs(MpiTransport::kTcp, "10.213.0.0/30");
  EXPECT_EQ(tcp, (std::vector<std::string>{"--mca", "pml", "ob1", "--mca", "btl", "tcp,self", "--mca",
                                            "btl_tcp_if_include", "10.213.0.0/30"}));
  EXPECT_EQ(MpirunTransportArgs(MpiTransport::kSharedMemory),
            (std::vector<std::string>{"--mca", "pml", "ob1", "--mca", "btl", "vader,self"}));
  EXPECT_EQ(ToString(MpiTransport::kTcp), "tcp");
}

}  // namespace
}  // namespace rdvo::train
