// Linked into every scal3r executable (the binary and the tests) as an object, not from the util
// archive: its only content is an entry of the executable's .preinit_array, which the dynamic loader
// runs before the initialisers of every shared library (libgomp and OpenBLAS read their environment
// there). See util/process_tuning.h.
#include "scal3r/util/process_tuning.h"

namespace {

void PreInit(int /*argc*/, char** argv, char** envp) { scal3r::TuneProcessBeforeLibraries(argv, envp); }

__attribute__((section(".preinit_array"), used)) void (*pre_init_entry)(int, char**, char**) = &PreInit;

}  // namespace
