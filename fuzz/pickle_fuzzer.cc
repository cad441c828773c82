// libFuzzer target: the pickle machine on arbitrary bytes, with a persistent-id loader that
// accepts torch-style storage ids. Any input must end in a value or a scal3r::Error, never a
// crash, hang or out-of-bounds read (run under ASan/UBSan by scripts/fuzz.sh).
#include <cstddef>
#include <cstdint>

#include "scal3r/io/pickle.h"
#include "scal3r/util/logging.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  scal3r::PickleDocument doc;
  scal3r::PickleOptions options;
  options.max_nodes = 1 << 20;
  options.max_memo_entries = 1 << 16;
  options.max_stack_size = 1 << 16;
  options.max_string_bytes = 1 << 20;
  const scal3r::PersistentLoad load = [](scal3r::PickleDocument* d, scal3r::PickleNode* pid) {
    scal3r::PickleNode* storage = d->New(scal3r::PickleKind::kStorage);
    storage->storage_key = pid->kind == scal3r::PickleKind::kString ? pid->text : "?";
    return storage;
  };
  try {
    scal3r::Unpickle(data, size, "fuzz input", &doc, load, options);
  } catch (const scal3r::Error&) {
  }
  return 0;
}
