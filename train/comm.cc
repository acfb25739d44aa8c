#include "train/comm.h"

#include <mpi.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace rdvo::train {
namespace {

void MpiCheck(int rc, const char* what) {
  if (rc != MPI_SUCCESS) {
    char msg[MPI_MAX_ERROR_STRING];
    int len = 0;
    MPI_Error_string(rc, msg, &len);
    throw std::runtime_error(std::string("MPI error in ") + what + ": " + std::string(msg, len));
  }
}

bool MpiIsInitialized() {
  int init = 0, fin = 0;
  MPI_Initialized(&init);
  MPI_Finalized(&fin);
  return init && !fin;
}

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// ---- collective watchdog (see SetCollectiveTimeout) ----
std::atomic<double> g_collective_timeout{0};
std::atomic<double> g_collective_since{0};  // 0 = not inside a collective
std::atomic<const char*> g_collective_name{""};
std::atomic<int> g_watchdog_rank{-1};

void WatchdogLoop() {
  for (;;) {
    const double timeout = g_collective_timeout.load();
    std::this_thread::sleep_for(std::chrono::milliseconds(timeout > 0 && timeout < 4 ? 100 : 500));
    const double since = g_collective_since.load();
    if (timeout <= 0 || since <= 0 || Now() - since <= timeout) continue;
    std::fprintf(stderr,
                 "rdvo: rank %d blocked in %s for more than %g s (--collective-timeout): a peer rank is dead or "
                 "hung; ending this rank (exit 3) so the launcher ends the job\n",
                 g_watchdog_rank.load(), g_collective_name.load(), timeout);
    std::fflush(stderr);
    std::_Exit(3);
  }
}

// Marks the calling thread as inside the collective `name` for the watchdog.
class CollectiveScope {
 public:
  explicit CollectiveScope(const char* name) {
    if (g_collective_timeout.load() <= 0) return;
    g_collective_name.store(name);
    g_collective_since.store(Now());
    active_ = true;
  }
  ~CollectiveScope() {
    if (active_) g_collective_since.store(0);
  }
  CollectiveScope(const CollectiveScope&) = delete;
  CollectiveScope& operator=(const CollectiveScope&) = delete;

 private:
  bool active_ = false;
};

}  // namespace

void SetCollectiveTimeout(double seconds) {
  if (!(seconds >= 0)) throw std::invalid_argument("collective timeout must be >= 0 s");
  g_collective_timeout.store(seconds);
  static std::once_flag started;
  if (seconds > 0) std::call_once(started, [] { std::thread(WatchdogLoop).detach(); });
}

double CollectiveTimeout() { return g_collective_timeout.load(); }

bool LaunchedByMpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "PMI_RANK"})
    if (std::getenv(v)) return true;
  return false;
}

MpiSession::MpiSession(int* argc, char*** argv, bool force_init) {
  if (MpiIsInitialized()) return;
  if (!force_init && !LaunchedByMpi()) return;
  int provided = 0;
  MpiCheck(MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
  initialized_here_ = true;
}

MpiSession::~MpiSession() {
  if (initialized_here_ && MpiIsInitialized()) MPI_Finalize();
}

Communicator::Communicator() {
  use_mpi_ = MpiIsInitialized();
  if (use_mpi_) {
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &world_);
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    g_watchdog_rank.store(rank_);
  }
}

void Communicator::Barrier() const {
  if (!use_mpi_ || world_ == 1) return;
  CollectiveScope scope("MPI_Barrier");
  MpiCheck(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier");
}

void Communicator::Abort(int code) const {
  std::fflush(stdout);
  std::fflush(stderr);
  if (use_mpi_ && world_ > 1) MPI_Abort(MPI_COMM_WORLD, code);
  std::exit(code);
}

void Communicator::Broadcast(torch::Tensor& tensor, int root) const {
  if (!use_mpi_ || world_ == 1) return;
  TORCH_CHECK(tensor.device().is_cpu() && tensor.is_contiguous(), "Broadcast needs a contiguous CPU tensor");
  const int64_t bytes = tensor.numel() * static_cast<int64_t>(tensor.element_size());
  auto* p = static_cast<char*>(tensor.data_ptr());
  const int64_t chunk = int64_t{1} << 28;
  CollectiveScope scope("MPI_Bcast");
  for (int64_t off = 0; off < bytes; off += chunk)
    MpiCheck(MPI_Bcast(p + off, static_cast<int>(std::min(chunk, bytes - off)), MPI_BYTE, root, MPI_COMM_WORLD),
             "MPI_Bcast");
}

void Communicator::BroadcastModule(torch::nn::Module& module) const {
  if (!use_mpi_ || world_ == 1) return;
  torch::NoGradGuard no_grad;
  auto bcast = [&](torch::Tensor t, const std::string& name) {
    if (!t.defined()) return;
    if (t.is_contiguous()) {
      Broadcast(t, 0);
    } else {
      auto c = t.contiguous();
      Broadcast(c, 0);
      t.copy_(c);
    }
  };
  for (auto& p : module.named_parameters(true)) bcast(p.value(), p.key());
  for (auto& b : module.named_buffers(true)) bcast(b.value(), b.key());
}

void Communicator::BroadcastString(std::string& s, int root) const {
  if (!use_mpi_ || world_ == 1) return;
  int64_t n = static_cast<int64_t>(s.size());
  CollectiveScope scope("MPI_Bcast");
  MpiCheck(MPI_Bcast(&n, 1, MPI_INT64_T, root, MPI_COMM_WORLD), "MPI_Bcast");
  s.resize(n);
  if (n > 0) MpiCheck(MPI_Bcast(s.data(), static_cast<int>(n), MPI_CHAR, root, MPI_COMM_WORLD), "MPI_Bcast");
}

void Communicator::AllreduceSum(float* data, int64_t count, int64_t chunk) const {
  if (!use_mpi_ || world_ == 1) return;
  TORCH_CHECK(chunk > 0, "allreduce chunk must be positive");
  CollectiveScope scope("MPI_Allreduce");
  for (int64_t off = 0; off < count; off += chunk)
    MpiCheck(MPI_Allreduce(MPI_IN_PLACE, data + off, static_cast<int>(std::min(chunk, count - off)), MPI_FLOAT,
                           MPI_SUM, MPI_COMM_WORLD),
             "MPI_Allreduce");
}

void Communicator::AllreduceSum(double* data, int64_t count) const {
  if (!use_mpi_ || world_ == 1) return;
  CollectiveScope scope("MPI_Allreduce");
  MpiCheck(MPI_Allreduce(MPI_IN_PLACE, data, static_cast<int>(count), MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD),
           "MPI_Allreduce");
}

bool Communicator::AnyRank(bool flag) const {
  if (!use_mpi_ || world_ == 1) return flag;
  int v = flag ? 1 : 0;
  CollectiveScope scope("MPI_Allreduce");
  MpiCheck(MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD), "MPI_Allreduce");
  return v != 0;
}

double Communicator::MaxOverRanks(double value) const {
  if (!use_mpi_ || world_ == 1) return value;
  CollectiveScope scope("MPI_Allreduce");
  MpiCheck(MPI_Allreduce(MPI_IN_PLACE, &value, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD), "MPI_Allreduce");
  return value;
}

void Communicator::AverageBuffers(torch::nn::Module& module) const {
  if (!use_mpi_ || world_ == 1) return;
  torch::NoGradGuard no_grad;
  for (auto& b : module.named_buffers(true)) {
    auto t = b.value();
    if (!t.defined() || !t.is_floating_point()) continue;
    auto d = t.to(torch::kDouble).contiguous();
    AllreduceSum(d.data_ptr<double>(), d.numel());
    d.div_(world_);
    t.copy_(d);
  }
}

std::pair<std::vector<torch::Tensor>, std::vector<torch::Tensor>> GradientSynchronizer::CollectState(
    const std::vector<torch::nn::Module*>& modules) {
  std::vector<torch::Tensor> params, buffers;
  for (auto* m : modules) {
    for (auto& p : m->named_parameters(true))
      if (p.value().requires_grad()) params.push_back(p.value());
    for (auto& b : m->named_buffers(true))
      if (b.value().defined() && b.value().is_floating_point()) buffers.push_back(b.value());
  }
  return {params, buffers};
}

GradientSynchronizer::GradientSynchronizer(std::vector<torch::Tensor> params, std::vector<torch::Tensor> buffers,
                                           int num_scalars, const Communicator& comm, int64_t chunk)
    : params_(std::move(params)), buffers_(std::move(buffers)), num_scalars_(num_scalars), comm_(comm),
      chunk_(chunk) {
  TORCH_CHECK(num_scalars_ >= 0 && chunk_ > 0, "GradientSynchronizer: bad scalar count or chunk");
  for (const auto& p : params_) {
    TORCH_CHECK(p.scalar_type() == torch::kFloat, "GradientSynchronizer: parameters must be float32");
    grad_count_ += p.numel();
  }
  for (const auto& b : buffers_) {
    TORCH_CHECK(b.is_floating_point(), "GradientSynchronizer: buffers must be floating point");
    buffer_count_ += b.numel();
  }
  flat_ = torch::zeros({grad_count_ + buffer_count_ + num_scalars_ + 3}, torch::kFloat);
  data_ = flat_.data_ptr<float>();
}

void GradientSynchronizer::SaveBuffers() {
  torch::NoGradGuard no_grad;
  if (saved_buffers_.size() != buffers_.size()) {
    saved_buffers_.clear();
    for (const auto& b : buffers_) saved_buffers_.push_back(torch::empty_like(b));
  }
  for (size_t i = 0; i < buffers_.size(); ++i) saved_buffers_[i].copy_(buffers_[i]);
  saved_valid_ = true;
}

GradientSynchronizer::Result GradientSynchronizer::Synchronize(const std::vector<double>& local_scalars,
                                                               bool local_non_finite, bool stop_requested,
                                                               bool checkpoint_requested) {
  TORCH_CHECK(static_cast<int>(local_scalars.size()) == num_scalars_, "GradientSynchronizer: expected ",
              num_scalars_, " scalars, got ", local_scalars.size());
  torch::NoGradGuard no_grad;
  const double t0 = Now();
  Result r;
  // Pack.
  int64_t off = 0;
  for (auto& p : params_) {
    auto dst = flat_.narrow(0, off, p.numel());
    if (p.grad().defined())
      dst.copy_(p.grad().reshape({-1}));
    else
      dst.zero_();
    off += p.numel();
  }
  for (auto& b : buffers_) {
    flat_.narrow(0, off, b.numel()).copy_(b.reshape({-1}));
    off += b.numel();
  }
  const bool grads_finite = grad_count_ == 0 || torch::isfinite(flat_.narrow(0, 0, grad_count_)).all().item<bool>();
  for (int i = 0; i < num_scalars_; ++i) data_[off + i] = static_cast<float>(local_scalars[i]);
  off += num_scalars_;
  data_[off] = (local_non_finite || !grads_finite) ? 1.0f : 0.0f;
  data_[off + 1] = stop_requested ? 1.0f : 0.0f;
  data_[off + 2] = checkpoint_requested ? 1.0f : 0.0f;

  const double t1 = Now();
  comm_.AllreduceSum(data_, flat_.numel(), chunk_);
  r.allreduce_seconds = Now() - t1;

  r.non_finite_ranks = static_cast<int>(std::lround(data_[off]));
  r.stop = data_[off + 1] > 0.5f;
  r.checkpoint = data_[off + 2] > 0.5f;
  const float inv = 1.0f / static_cast<float>(comm_.world());
  if (comm_.world() > 1) flat_.narrow(0, 0, off).mul_(inv);
  // Non-finite values propagate through the sum, so every rank reaches the same decision.
  const bool reduced_finite = grad_count_ == 0 || torch::isfinite(flat_.narrow(0, 0, grad_count_)).all().item<bool>();
  r.skip = r.non_finite_ranks > 0 || !reduced_finite;
  r.scalars.resize(num_scalars_);
  for (int i = 0; i < num_scalars_; ++i) r.scalars[i] = data_[grad_count_ + buffer_count_ + i];

  // Unpack.
  off = 0;
  for (auto& p : params_) {
    if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
    if (r.skip)
      p.mutable_grad().zero_();
    else
      p.mutable_grad().copy_(flat_.narrow(0, off, p.numel()).view_as(p));
    off += p.numel();
  }
  for (size_t i = 0; i < buffers_.size(); ++i) {
    auto& b = buffers_[i];
    if (r.skip && saved_valid_)
      b.copy_(saved_buffers_[i]);  // identical on every rank: they were synchronised after the last step
    else if (comm_.world() > 1)
      b.copy_(flat_.narrow(0, off, b.numel()).view_as(b));
    off += b.numel();
  }
  saved_valid_ = false;
  r.seconds = Now() - t0;
  return r;
}

}  // namespace rdvo::train
