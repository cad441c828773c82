// Several processes working as one, on PyTorch's own distributed engine (c10d, in libtorch): a
// TCPStore rendezvous hosted by rank 0, and a process group for the collectives, Gloo on the CPU
// (ProcessGroupGloo, in Debian's libtorch 1.13) or NCCL on CUDA (ProcessGroupNCCL, only in a libtorch
// built with it). What the trainer and the benchmark need and nothing more: bucketed all-reduce and
// broadcast of tensors, a barrier, the store's atomic counter and keys (a shared work queue), a
// wait for every rank that fails when a rank stops, and failures that name the rank.
//
// Launch: one process per rank with torchrun's environment (RANK, WORLD_SIZE, LOCAL_RANK,
// MASTER_ADDR, MASTER_PORT; ReadDistEnvironment) or the same as flags. Gloo's sockets are bound to
// GLOO_SOCKET_IFNAME's interface when set, to 127.0.0.1 when MASTER_ADDR is a loopback address,
// else to the address this host's name resolves to (c10d's default device).
//
// Liveness: every rank bumps a heartbeat counter in the store every 0.5 s from a thread with its own
// store connection. When a collective or a store call fails, the error names this rank and what it
// could find out about the others: an error a rank published before it ended (ReportError), the
// ranks whose heartbeat stopped, or rank 0's store being gone (rank 0 ended).
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "scal3r/dist/dist_options.h"
#include "scal3r/dist/group_error.h"

namespace scal3r {
namespace dist {

// The backend for `device`: options.backend, or the default. Throws scal3r::Error for an unknown
// name or NCCL in a build without it (Debian's libtorch is CPU-only).
std::string ResolveBackend(const DistOptions& options, const torch::Device& device);

// An exception's message without c10::Error's C++ backtrace.
std::string ErrorMessage(const std::exception& e);

class ProcessGroup {
 public:
  // The rendezvous (rank 0 hosts the store and waits for the others) and the process group. Throws
  // scal3r::Error for bad options, GroupError naming the address and the timeout when the
  // rendezvous fails (a rank not started, another port, the port in use on rank 0).
  static std::unique_ptr<ProcessGroup> Create(const DistOptions& options, const torch::Device& device);
  ~ProcessGroup();
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;

  int rank() const;
  int world_size() const;
  const std::string& backend() const;
  const DistOptions& options() const;

  // Every tensor (same shapes and dtypes on every rank) replaced by rank `root`'s, in place,
  // flattened into buckets of at most `bucket_bytes` (one collective per bucket).
  void Broadcast(const std::vector<torch::Tensor>& tensors, int root = 0, int64_t bucket_bytes = 25 << 20);
  // Every tensor replaced by the mean over the ranks, in place, bucketed as Broadcast; tensors of
  // one bucket share a dtype. Returns the seconds spent.
  double AllReduceMean(const std::vector<torch::Tensor>& tensors, int64_t bucket_bytes = 25 << 20);
  // The sum over the ranks, in place.
  void AllReduceSum(const torch::Tensor& tensor);
  void Barrier();
  // Rank root's bytes on every rank.
  std::vector<uint8_t> BroadcastBytes(const std::vector<uint8_t>& bytes, int root = 0);
  // Rank root's file `path` written to `copy` on the other ranks (atomically, streamed in chunks of
  // `chunk_bytes`: checkpoints of several GB need no more memory than a chunk). Throws
  // scal3r::Error on the root for an unreadable file (the others then fail with a GroupError).
  void BroadcastFile(const std::filesystem::path& path, const std::filesystem::path& copy, int root = 0,
                     int64_t chunk_bytes = 64 << 20);
  // Throws GroupError when another rank has published an error (ReportError): a check between
  // long pieces of work that use no collective.
  void CheckPeers();

  // The store (TCPStore on rank 0), keys under a prefix of this group. Add is atomic: a counter
  // shared by the ranks (a work queue).
  int64_t Add(const std::string& key, int64_t delta);
  void Set(const std::string& key, const std::string& value);
  // Waits for the key up to the timeout.
  std::string Get(const std::string& key);
  bool Has(const std::string& key);

  // This rank is at `name`; returns when every rank is, however long that takes, as long as the
  // ranks not there yet keep their heartbeat (for waits longer than a collective's timeout, e.g. the
  // ranks of a benchmark finishing their last sequences). Throws GroupError naming a rank that
  // stopped.
  void WaitForAll(const std::string& name);

  // Publishes this rank's error for the others (their failure messages quote it); best effort.
  void ReportError(const std::string& what);

  // The end of the work: every rank waits until all are here (rank 0 hosts the store, so it must
  // close last). Called on success; the destructor does not wait.
  void Finish();

  struct Impl;

 private:
  explicit ProcessGroup(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// body(group) with a process group when options.enabled() (then Finish on success; on an exception
// the error is published to the other ranks, ReportError, and rethrown), else body(nullptr).
template <typename Body>
auto RunInGroup(const DistOptions& options, const torch::Device& device, Body&& body) -> decltype(body(nullptr)) {
  if (!options.enabled()) return body(nullptr);
  std::unique_ptr<ProcessGroup> group = ProcessGroup::Create(options, device);
  try {
    auto result = body(group.get());
    group->Finish();
    return result;
  } catch (const std::exception& e) {
    group->ReportError(ErrorMessage(e));
    throw;
  }
}

}  // namespace dist
}  // namespace scal3r
