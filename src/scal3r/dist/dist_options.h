// Where a process of a multi-process run stands (its rank, the group's size, the rendezvous) and
// how it is read from torchrun's environment; no libtorch (dist/process_group.h runs the group).
#pragma once

#include <string>

namespace scal3r {
namespace dist {

struct DistOptions {
  int rank = 0;
  int world_size = 1;  // 1: no process group
  int local_rank = 0;  // the CUDA device of this rank on its node
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  // "gloo", "nccl", or "" = NCCL for CUDA when this build has it, else Gloo.
  std::string backend;
  // Bound on the rendezvous, every collective and a wait for a rank that stopped answering.
  double timeout_s = 1800.0;

  bool enabled() const { return world_size > 1; }
  bool Check() const;
};

// Fills `options` from torchrun's variables where they are set (RANK, WORLD_SIZE, LOCAL_RANK,
// MASTER_ADDR, MASTER_PORT). Throws scal3r::Error naming the variable and its value when it is not a
// number in range.
void ReadDistEnvironment(DistOptions* options);


// Whether this build has c10d's NCCL process group (a CUDA libtorch built with it).
bool HaveNccl();

}  // namespace dist
}  // namespace scal3r
