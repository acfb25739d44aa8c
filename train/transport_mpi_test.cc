// The transport entries of train_trainer_mpi_test (train/CMakeLists.txt) run the 2-rank gradient test
// with mpirun arguments that select one transport: shared memory, TCP over loopback, TCP between two
// network namespaces. This case proves from inside the ranks that the transport the entry asked for
// (RDVO_TEST_EXPECT_TRANSPORT = shm | tcp; RDVO_TEST_EXPECT_TCP_SUBNET, RDVO_TEST_EXPECT_NETNS=distinct)
// carried the allreduce, and reports the allreduce time of the trainer's gradient buffer over it. The
// plain entry filters this suite out.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "train/comm.h"
#include "train/transport.h"

namespace rdvo::train {
namespace {

std::string Env(const char* name) {
  const char* v = std::getenv(name);
  return v ? v : "";
}

TEST(MpiTransport, TheTransportAskedForCarriesTheAllreduce) {
  const std::string expect = Env("RDVO_TEST_EXPECT_TRANSPORT");
  ASSERT_TRUE(expect == "shm" || expect == "tcp")
      << "RDVO_TEST_EXPECT_TRANSPORT must be shm or tcp (set by the transport entries), got '" << expect << "'";
  Communicator comm;
  ASSERT_EQ(comm.world(), 2);
  // The trainer's buffer for tiny: every gradient and floating buffer (train/comm.h GradientSynchronizer).
  const auto cfg = model::ModelConfig::Preset("tiny");
  model::DepthNet depth(cfg);
  model::PoseNet pose(cfg);
  const auto state = GradientSynchronizer::CollectState({depth.ptr().get(), pose.ptr().get()});
  int64_t count = 0;
  for (const auto& group : {state.first, state.second})
    for (const auto& t : group) count += t.numel();
  std::vector<float> buffer(count, 1.0f + comm.rank());
  comm.AllreduceSum(buffer.data(), count);  // also opens the rank-to-rank connections
  EXPECT_EQ(buffer.front(), 3.0f);
  EXPECT_EQ(buffer.back(), 3.0f);

  const TransportObservation seen = ObserveTransport(comm);
  if (comm.is_root()) std::printf("transport observed: %s\n", seen.Describe().c_str());
  if (expect == "tcp") {
    EXPECT_EQ(seen.ranks_with_tcp_peer, 2) << "expected rank-to-rank TCP connections: " << seen.Describe();
    EXPECT_EQ(seen.ranks_with_shared_memory, 0) << "a shared-memory transport is mapped: " << seen.Describe();
    const std::string subnet = Env("RDVO_TEST_EXPECT_TCP_SUBNET");
    if (!subnet.empty())
      for (const auto& [peer, c] : seen.tcp_to_ranks)
        EXPECT_TRUE(Ipv4InSubnet(c.first, subnet) && Ipv4InSubnet(c.second, subnet))
            << c.first << " -> " << c.second << " (rank " << peer << ") is outside " << subnet;
  } else {
    EXPECT_EQ(seen.ranks_with_shared_memory, 2) << "expected shared-memory segments: " << seen.Describe();
    EXPECT_EQ(seen.ranks_with_tcp_peer, 0) << "ranks talk over TCP: " << seen.Describe();
  }
  ASSERT_EQ(seen.network_namespaces.size(), 2u);
  if (Env("RDVO_TEST_EXPECT_NETNS") == "distinct")
    EXPECT_NE(seen.network_namespaces[0], seen.network_namespaces[1]) << "both ranks in one network namespace";

  // Allreduce time of the buffer over this transport: median of 9, the slower rank's time.
  std::vector<double> ms;
  for (int i = 0; i < 9; ++i) {
    comm.Barrier();
    const auto t0 = std::chrono::steady_clock::now();
    comm.AllreduceSum(buffer.data(), count);
    ms.push_back(comm.MaxOverRanks(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count()));
  }
  std::sort(ms.begin(), ms.end());
  if (comm.is_root())
    std::printf("allreduce over %s of the tiny gradient buffer (%lld floats, %.2f MB): median %.3f ms, min %.3f ms\n",
                expect.c_str(), static_cast<long long>(count), count * 4e-6, ms[ms.size() / 2], ms.front());
  RecordProperty("transport", expect);
  RecordProperty("allreduce_median_us", static_cast<int>(ms[ms.size() / 2] * 1e3));
}

}  // namespace
}  // namespace rdvo::train
