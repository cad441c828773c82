// A place-recognition index over keyframe descriptors (unit vectors, inner product = cosine).
// FAISS stays behind this interface (faiss_place_index.cc).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "scal3r/util/binary_archive.h"
#include "scal3r/util/types.h"

namespace scal3r {

struct PlaceMatch {
  keyframe_t keyframe_id = 0;
  float similarity = 0.0f;
};

struct PlaceIndexOptions {
  int64_t dimension = 8448;  // descriptor length. >= 1.
  // faiss index_factory description with inner-product metric; "Flat" is the reference's
  // IndexFlatIP (exact).
  std::string description = "Flat";

  bool Check() const;
};

class PlaceIndex {
 public:
  virtual ~PlaceIndex() = default;
  static std::unique_ptr<PlaceIndex> Create(const PlaceIndexOptions& options);
  // Throws scal3r::Error for a descriptor of the wrong length.
  virtual void Add(keyframe_t keyframe_id, const Eigen::VectorXf& descriptor) = 0;
  // The best `max_results` matches, highest similarity first (fewer when the index is smaller).
  virtual std::vector<PlaceMatch> Query(const Eigen::VectorXf& descriptor, int max_results) const = 0;
  virtual int64_t size() const = 0;
  // The whole index (its vectors and ids, in the index's own serialisation) into a run checkpoint,
  // and back into an index made with the same options (replacing what it holds).
  virtual void Save(BinaryWriter& w) const = 0;
  virtual void Load(BinaryReader& r) = 0;
};

}  // namespace scal3r
