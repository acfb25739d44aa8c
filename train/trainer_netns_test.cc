// Ranks on two "machines": the 2-rank gradient test of train_trainer_mpi_test with each rank in its own
// network namespace, the two joined by a veth pair on a private /30 (10.213.x.y) that this test creates
// and removes itself (also when it fails: RAII, and namespaces left by a killed run are removed by the
// next one), TCP between the namespaces the only transport. Inside, TheTransportAskedForCarriesTheAllreduce
// asserts rank-to-rank TCP on the veth subnet and distinct namespaces, and the gradient case compares the
// allreduced gradient with the shared-memory entry's (the ctest fixture runs that entry first).
//
// What Open MPI's runtime needs: mpirun's PMIx server (PMIx 4, TCP only) listens on 127.0.0.1, which a
// process in another network namespace cannot reach (loopback is per namespace), so
// `mpirun -np 1 ip netns exec A prog : -np 1 ip netns exec B prog` fails in MPI_Init. As on real nodes,
// each namespace gets its own daemon: mpirun runs inside namespace A and its rsh launcher starts orted in
// namespace B through train/netns_launch_agent.sh (`ip netns exec` in place of ssh); the daemons talk
// over the veth (oob_tcp_if_include), each rank to its own daemon over its namespace's loopback, and the
// ranks to each other over the veth (btl tcp, btl_tcp_if_include).
//
// Skip rule: not root, or the kernel or container refuses network namespaces or veth links ("Operation
// not permitted" and the like) -> skipped with the refusing command and its message, also under CI (a
// limit of the machine, not something the project installs). A missing `ip` (iproute2, installed by
// scripts/setup.sh) is a missing prerequisite: a failure under CI. Any other failure is a failure.
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "tests/test_util.h"

namespace {

using rdvo::testing::RunCommand;

std::string Env(const char* name, const std::string& fallback = "") {
  const char* v = std::getenv(name);
  return v && *v ? v : fallback;
}

std::string Quote(const std::string& s) { return "'" + s + "'"; }

// The namespaces of `ip netns list` named by this test.
std::vector<std::pair<std::string, long>> OurNamespaces() {
  std::vector<std::pair<std::string, long>> out;
  std::istringstream list(RunCommand("ip netns list").output);
  const std::regex name("^(rdvo-nstest-([0-9]+)-[ab])\\b");
  std::smatch m;
  for (std::string line; std::getline(list, line);)
    if (std::regex_search(line, m, name)) out.push_back({m[1], std::stol(m[2])});
  return out;
}

// Namespaces of runs whose process is gone (killed by a timeout before its cleanup ran).
void RemoveStaleNamespaces() {
  for (const auto& [ns, pid] : OurNamespaces())
    if (kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) RunCommand("ip netns del " + ns);
}

// Two network namespaces joined by a veth pair, named after this process, removed in the destructor.
class NamespacePair {
 public:
  explicit NamespacePair(long id)
      : a_("rdvo-nstest-" + std::to_string(id) + "-a"), b_("rdvo-nstest-" + std::to_string(id) + "-b"),
        veth_a_("rvt" + std::to_string(id) + "a"), veth_b_("rvt" + std::to_string(id) + "b") {
    const long x = (id / 64) % 256, y = (id % 64) * 4;  // a /30 of 10.213.0.0/16
    const std::string net = "10.213." + std::to_string(x) + ".";
    subnet_ = net + std::to_string(y) + "/30";
    ip_a_ = net + std::to_string(y + 1);
    ip_b_ = net + std::to_string(y + 2);
  }
  ~NamespacePair() { Remove(); }
  NamespacePair(const NamespacePair&) = delete;
  NamespacePair& operator=(const NamespacePair&) = delete;

  // Creates both namespaces and the link; "" on success, else the failing command and its output.
  std::string Create() {
    const std::vector<std::string> steps = {
        "ip netns add " + a_,
        "ip netns add " + b_,
        "ip link add " + veth_a_ + " type veth peer name " + veth_b_,
        "ip link set " + veth_a_ + " netns " + a_,
        "ip link set " + veth_b_ + " netns " + b_,
        "ip -n " + a_ + " addr add " + ip_a_ + "/30 dev " + veth_a_,
        "ip -n " + b_ + " addr add " + ip_b_ + "/30 dev " + veth_b_,
        "ip -n " + a_ + " link set lo up",
        "ip -n " + b_ + " link set lo up",
        "ip -n " + a_ + " link set " + veth_a_ + " up",
        "ip -n " + b_ + " link set " + veth_b_ + " up",
    };
    created_ = true;
    for (const auto& step : steps) {
      const auto r = RunCommand(step);
      if (r.exit_code != 0) return "`" + step + "` exited " + std::to_string(r.exit_code) + ": " + r.output;
    }
    return "";
  }
  // Deletes whatever of the pair exists (a namespace's veth end goes with it); "" when nothing is left.
  std::string Remove() {
    if (!created_) return "";
    created_ = false;
    RunCommand("ip link del " + veth_a_);  // still in the root namespace when Create stopped early
    for (const auto& ns : {a_, b_}) RunCommand("ip netns del " + ns);
    std::string left;
    for (const auto& [ns, pid] : OurNamespaces())
      if (ns == a_ || ns == b_) left += " " + ns;
    if (RunCommand("ip link show " + veth_a_).exit_code == 0) left += " " + veth_a_;
    return left;
  }
  const std::string& a() const { return a_; }
  const std::string& b() const { return b_; }
  const std::string& subnet() const { return subnet_; }

 private:
  std::string a_, b_, veth_a_, veth_b_, subnet_, ip_a_, ip_b_;
  bool created_ = false;
};

// What a machine without network namespaces or veth says (container without CAP_NET_ADMIN, no module).
bool IsRefusal(const std::string& error) {
  for (const char* s : {"Operation not permitted", "Permission denied", "Operation not supported",
                        "Unknown device type", "Cannot create namespace", "mount --make-shared"})
    if (error.find(s) != std::string::npos) return true;
  return false;
}

TEST(TrainerNetns, GradientOf2RanksInTwoNetworkNamespacesOverTcp) {
  if (geteuid() != 0)
    GTEST_SKIP() << "network namespaces need root (CAP_NET_ADMIN); running as uid " << geteuid();
  RDVO_REQUIRE_PREREQUISITE(RunCommand("ip -V").exit_code == 0, "ip (iproute2; scripts/setup.sh installs it)");
  const std::string binary = Env("RDVO_TRAINER_MPI_TEST");
  ASSERT_FALSE(binary.empty()) << "RDVO_TRAINER_MPI_TEST (the train_trainer_mpi_test binary) is not set";
  const std::string agent =
      Env("RDVO_NETNS_AGENT", (rdvo::testing::SourceDir() / "train" / "netns_launch_agent.sh").string());
  ASSERT_EQ(access(agent.c_str(), X_OK), 0) << agent << " is not executable";
  RemoveStaleNamespaces();
  NamespacePair ns(static_cast<long>(getpid()));
  const std::string error = ns.Create();
  if (!error.empty()) {
    if (IsRefusal(error)) GTEST_SKIP() << "this machine refuses network namespaces or veth links: " << error;
    FAIL() << "creating the network namespaces failed: " << error;
  }
  char host[256] = {};
  ASSERT_EQ(gethostname(host, sizeof(host) - 1), 0);
  const double scale = rdvo::testing::TimeoutScale();
  std::ostringstream cmd;
  // A bound on the wait for mpirun (below ctest's timeout, so the cleanup still runs), scaled.
  cmd << "timeout -k 10 " << static_cast<int>(240 * scale) << " ip netns exec " << ns.a() << " "
      << Quote(Env("RDVO_MPIRUN", "mpirun")) << " -np 2 --host " << host << ":1," << ns.b() << ":1"
      << " --bind-to none --mca plm_rsh_agent " << Quote(agent) << " --mca oob_tcp_if_include " << ns.subnet()
      << " --mca pml ob1 --mca btl tcp,self --mca btl_tcp_if_include " << ns.subnet()
      << " -x OMP_NUM_THREADS=1 -x RDVO_TEST_EXPECT_TRANSPORT=tcp -x RDVO_TEST_EXPECT_TCP_SUBNET=" << ns.subnet()
      << " -x RDVO_TEST_EXPECT_NETNS=distinct -x RDVO_TEST_TIMEOUT_SCALE=" << scale;
  const std::string ref = Env("RDVO_TEST_GRADIENT_REF");
  if (!ref.empty()) cmd << " -x RDVO_TEST_GRADIENT_REF=" << Quote(ref);
  cmd << " " << Quote(binary)
      << " --gtest_filter=TrainerMpi.GradientOf2RanksEquals1RankWith2Windows:MpiTransport.*";
  std::printf("namespaces %s + %s, veth subnet %s\n%s\n", ns.a().c_str(), ns.b().c_str(), ns.subnet().c_str(),
              cmd.str().c_str());
  const auto r = RunCommand(cmd.str());
  // The inner run's lines, indented (its rdvo-test-counts line is not this binary's).
  std::istringstream lines(r.output);
  for (std::string line; std::getline(lines, line);) std::printf("  | %s\n", line.c_str());
  std::fflush(stdout);
  EXPECT_EQ(r.exit_code, 0) << "the 2-rank run between the namespaces failed";
  EXPECT_NE(r.output.find("rdvo-test-counts: passed 2 failed 0 skipped 0"), std::string::npos)
      << "expected the gradient case and the transport case to pass";
  if (!ref.empty()) EXPECT_NE(r.output.find("vs the shared-memory run's"), std::string::npos);
  EXPECT_EQ(ns.Remove(), "") << "left behind";
}

}  // namespace
