// libFuzzer target: the whole checkpoint loader (zip container, legacy stream, safetensors header,
// flattening, tensor view validation) on arbitrary bytes.
#include <cstddef>
#include <cstdint>

#include "scal3r/io/checkpoint.h"
#include "scal3r/util/logging.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const scal3r::Checkpoint checkpoint =
        scal3r::LoadCheckpoint(scal3r::MappedFile::FromBytes(data, size, "fuzz input"));
    // Touch every element the views claim, so a view past its storage would be caught.
    double sum = 0.0;
    for (const auto& tensor : checkpoint.tensors) {
      if (tensor.view.numel() < (1 << 16)) sum += tensor.view.SumFloat64();
    }
    (void)sum;
  } catch (const scal3r::Error&) {
  }
  return 0;
}
