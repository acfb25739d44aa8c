// MPI data parallelism for training: session RAII, a communicator that also works as a single rank
// without mpirun, parameter/buffer broadcast, and ONE fused in-place allreduce per step.
//
// Batch norm: each rank normalises with its own batch statistics (not synchronised); the running
// statistics (every floating-point buffer) ride in the same fused allreduce as the gradients and are
// averaged every step, so buffers, like parameters, are identical on every rank at all times and in
// particular when rank 0 writes a checkpoint.
#pragma once

#include <torch/nn/module.h>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

namespace rdvo::train {

// True when this process was started by mpirun/srun (OpenMPI, PMI or PMIx environment).
bool LaunchedByMpi();

// Initialises MPI (MPI_THREAD_FUNNELED) when launched by mpirun, or when force_init is set; finalises
// in the destructor if it initialised. Without mpirun nothing is initialised and the communicator
// runs as one rank without any MPI call.
class MpiSession {
 public:
  MpiSession(int* argc, char*** argv, bool force_init = false);
  ~MpiSession();
  MpiSession(const MpiSession&) = delete;
  MpiSession& operator=(const MpiSession&) = delete;
  bool initialized_here() const { return initialized_here_; }

 private:
  bool initialized_here_ = false;
};

// Collective watchdog: with seconds > 0, a background thread ends this process (exit status 3, one
// line on stderr naming the rank and the operation) when one MPI collective of this file has blocked
// for longer than `seconds`. mpirun/srun then end the whole job, so a hung peer (alive but stuck, e.g.
// SIGSTOP or a dead NFS mount) cannot keep the job waiting forever; a *dead* peer is already noticed
// by mpirun itself, which aborts the job within a second or two. 0 (default) = off.
void SetCollectiveTimeout(double seconds);
double CollectiveTimeout();

class Communicator {
 public:
  // MPI_COMM_WORLD when MPI is initialised, otherwise a single local rank.
  Communicator();
  int rank() const { return rank_; }
  int world() const { return world_; }
  bool is_root() const { return rank_ == 0; }
  bool uses_mpi() const { return use_mpi_; }

  void Barrier() const;
  // Ends every rank of the job (MPI_Abort) when running under MPI with more than one rank, else
  // std::exit(code). For errors that only some ranks see (e.g. rank 0 cannot write a checkpoint):
  // returning normally would leave the other ranks blocked in their next collective, and this rank
  // in MPI_Finalize, forever.
  [[noreturn]] void Abort(int code) const;
  // In-place broadcast of a contiguous CPU tensor from `root`.
  void Broadcast(torch::Tensor& tensor, int root = 0) const;
  // Every parameter and buffer of `module` from rank 0 (in named order; shapes must agree).
  void BroadcastModule(torch::nn::Module& module) const;
  void BroadcastString(std::string& s, int root = 0) const;
  // In-place sum over ranks, in chunks of at most `chunk` elements (default 4M floats).
  void AllreduceSum(float* data, int64_t count, int64_t chunk = int64_t{1} << 22) const;
  void AllreduceSum(double* data, int64_t count) const;
  bool AnyRank(bool flag) const;
  double MaxOverRanks(double value) const;
  // Averages every floating-point buffer of `module` (BN running stats) over ranks, in place.
  void AverageBuffers(torch::nn::Module& module) const;

 private:
  bool use_mpi_ = false;
  int rank_ = 0;
  int world_ = 1;
};

// The per-step synchronisation of data-parallel training. One float32 buffer, allocated once:
//   [ gradients of params | floating buffers | scalars | non-finite flag | stop flag | checkpoint flag ]
// Synchronize() packs, runs ONE in-place allreduce (chunked), divides by the world size and unpacks
// averaged gradients and buffers. A step is skipped on every rank when any rank flagged a non-finite
// loss or gradient (the flag is summed; non-finite values also propagate through the sum).
class GradientSynchronizer {
 public:
  struct Result {
    bool skip = false;              // some rank had a non-finite loss/gradient: nobody steps
    int non_finite_ranks = 0;       // number of ranks that flagged it
    bool stop = false;              // some rank asked to stop (signal)
    bool checkpoint = false;        // some rank asked for a checkpoint after this step (rank 0's timer)
    std::vector<double> scalars;    // local scalars averaged over ranks
    double seconds = 0;             // wall time of pack + allreduce + unpack
    double allreduce_seconds = 0;   // wall time of the allreduce calls only
  };

  GradientSynchronizer(std::vector<torch::Tensor> params, std::vector<torch::Tensor> buffers,
                       int num_scalars, const Communicator& comm, int64_t chunk = int64_t{1} << 22);
  // Convenience: all parameters and floating-point buffers of the modules, in named order.
  static std::pair<std::vector<torch::Tensor>, std::vector<torch::Tensor>> CollectState(
      const std::vector<torch::nn::Module*>& modules);

  // Copies the floating buffers (BN running statistics) before the forward pass of a step. When the
  // step is then skipped (non-finite somewhere), Synchronize restores these copies on every rank
  // instead of averaging the buffers the bad forward pass updated, so a NaN batch cannot poison them.
  void SaveBuffers();
  Result Synchronize(const std::vector<double>& local_scalars, bool local_non_finite, bool stop_requested,
                     bool checkpoint_requested = false);
  int64_t size() const { return flat_.numel(); }
  const torch::Tensor& flat() const { return flat_; }
  const float* data_ptr_at_construction() const { return data_; }

 private:
  std::vector<torch::Tensor> params_, buffers_;
  int num_scalars_;
  const Communicator& comm_;
  int64_t chunk_;
  int64_t grad_count_ = 0, buffer_count_ = 0;
  torch::Tensor flat_;
  float* data_ = nullptr;
  std::vector<torch::Tensor> saved_buffers_;  // copies made by SaveBuffers()
  bool saved_valid_ = false;                  // SaveBuffers() was called since the last Synchronize()
};

}  // namespace rdvo::train
