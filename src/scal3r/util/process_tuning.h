// Process-wide settings of the libraries under libtorch that they read only once, when they are
// loaded: OpenMP's wait policy, OpenBLAS's kernel choice, and glibc's heap. Set before any shared
// library initialiser runs (an ELF pre-initialiser in every scal3r executable, see
// process_tuning_preinit.cc), which executes the program once more with the variables added when
// the environment lacks them: before any library has initialised (~0.17 s here: the loader maps and
// relocates libtorch twice).
//
// Why (measured on this 2-core AVX-512 VM, `scal3r bench forward`, fp32, same binary, see the
// README "Speed"): with the libraries' defaults the cores spend most of a frame in libgomp's
// spin-wait after every parallel region and OpenBLAS's helper thread's sched_yield loop fighting
// over the same two cores, in page faults on tensors glibc mmaps and unmaps for every call, and
// OpenBLAS 0.3.21 falls back to its Haswell kernels on a CPU model it does not know.
//
// What is set, each only where the user has not set it already:
// - OMP_WAIT_POLICY=PASSIVE: OpenMP threads sleep instead of spinning between parallel regions.
// - OPENBLAS_CORETYPE=SKYLAKEX: on a CPU with AVX-512 (F, CD, BW, DQ, VL); it is the core OpenBLAS
//   picks on the AVX-512 CPUs it knows (its later cores use the same float32 / float64 kernels).
// - glibc's heap (mallopt): no mmap for large blocks, no trimming, 64 MiB top pad: tensors reuse the
//   process's own memory instead of fresh zero pages. The heap's size stays at its peak.
// SCAL3R_TUNING=off in the environment leaves everything at the libraries' defaults.
#pragma once

#include <string>
#include <vector>

namespace scal3r {

struct ProcessTuning {
  // False when SCAL3R_TUNING=off (or the pre-initialiser did not run: a program without it).
  bool enabled = false;
  // The values this process runs with ("" = unset: the library's default) and whether scal3r set them.
  std::string omp_wait_policy;
  bool omp_wait_policy_set = false;
  std::string openblas_coretype;
  bool openblas_coretype_set = false;
  // The heap settings above were applied.
  bool heap_keeps_memory = false;
  // OpenBLAS's own name of the kernels it runs ("" when the process's BLAS is not OpenBLAS).
  std::string openblas_core;
};

// The variables the pre-initialiser added to this process's environment (children inherit them): for
// a child that must run with the libraries' defaults (SCAL3R_TUNING=off and these unset).
std::vector<std::string> VariablesAddedByTuning();

// What the pre-initialiser did, and OpenBLAS's kernel name now.
ProcessTuning GetProcessTuning();

// The pre-initialiser's body: reads SCAL3R_TUNING, applies the heap settings and, if a library
// variable has to be added, executes /proc/self/exe again with `argv` and `envp` plus those variables
// (libc's initialiser would reset a changed environment; in the new image nothing is missing, so it
// runs on). Idempotent; uses nothing that needs a constructor. argv/envp null: the heap only.
void TuneProcessBeforeLibraries(char** argv, char** envp);

}  // namespace scal3r
