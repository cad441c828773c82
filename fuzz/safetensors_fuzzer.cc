// libFuzzer target: the safetensors header parser and validator on arbitrary bytes.
#include <cstddef>
#include <cstdint>

#include "scal3r/io/safetensors.h"
#include "scal3r/util/logging.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const scal3r::Checkpoint checkpoint =
        scal3r::ReadSafetensors(scal3r::MappedFile::FromBytes(data, size, "fuzz input"));
    for (const auto& tensor : checkpoint.tensors) {
      if (tensor.view.numel() < (1 << 16)) (void)tensor.view.SumFloat64();
    }
  } catch (const scal3r::Error&) {
  }
  return 0;
}
