#include <faiss/IndexFlat.h>
#include <faiss/IndexIDMap.h>
#include <faiss/impl/io.h>
#include <faiss/index_factory.h>
#include <faiss/index_io.h>

#include "scal3r/mapping/place_index.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace {

class FaissPlaceIndex : public PlaceIndex {
 public:
  explicit FaissPlaceIndex(const PlaceIndexOptions& options) : dimension_(options.dimension) {
    try {
      base_.reset(faiss::index_factory(static_cast<int>(options.dimension), options.description.c_str(),
                                       faiss::METRIC_INNER_PRODUCT));
    } catch (const std::exception& e) {
      SCAL3R_THROW() << "cannot build a faiss index '" << options.description << "': " << e.what();
    }
    index_ = std::make_unique<faiss::IndexIDMap>(base_.get());
    description_ = options.description;
  }

  void Add(keyframe_t keyframe_id, const Eigen::VectorXf& descriptor) override {
    SCAL3R_THROW_CHECK(descriptor.size() == dimension_)
        << "place descriptor has " << descriptor.size() << " values, the index " << dimension_;
    const faiss::Index::idx_t id = keyframe_id;
    index_->add_with_ids(1, descriptor.data(), &id);
  }

  std::vector<PlaceMatch> Query(const Eigen::VectorXf& descriptor, int max_results) const override {
    SCAL3R_THROW_CHECK(descriptor.size() == dimension_)
        << "place descriptor has " << descriptor.size() << " values, the index " << dimension_;
    const int k = static_cast<int>(std::min<int64_t>(max_results, index_->ntotal));
    std::vector<PlaceMatch> matches;
    if (k <= 0) return matches;
    std::vector<float> distances(static_cast<size_t>(k));
    std::vector<faiss::Index::idx_t> labels(static_cast<size_t>(k));
    index_->search(1, descriptor.data(), k, distances.data(), labels.data());
    for (int i = 0; i < k; ++i) {
      if (labels[static_cast<size_t>(i)] < 0) continue;
      matches.push_back({labels[static_cast<size_t>(i)], distances[static_cast<size_t>(i)]});
    }
    return matches;
  }

  int64_t size() const override { return index_->ntotal; }

  void Save(BinaryWriter& w) const override {
    faiss::VectorIOWriter bytes;
    try {
      faiss::write_index(index_.get(), &bytes);
    } catch (const std::exception& e) {
      SCAL3R_THROW() << "cannot serialise the faiss index: " << e.what();
    }
    w.Tag("place_index");
    w.PutString(description_);
    w.Put<int64_t>(dimension_);
    w.PutVector(bytes.data);
  }

  void Load(BinaryReader& r) override {
    r.Expect("place_index");
    const std::string description = r.GetString();
    const int64_t dimension = r.Get<int64_t>();
    SCAL3R_THROW_CHECK(description == description_ && dimension == dimension_)
        << r.name() << ": a place index '" << description << "' of dimension " << dimension << ", the options give '"
        << description_ << "' of " << dimension_;
    faiss::VectorIOReader bytes;
    bytes.data = r.GetVector<uint8_t>();
    faiss::Index* loaded = nullptr;
    try {
      loaded = faiss::read_index(&bytes);
    } catch (const std::exception& e) {
      SCAL3R_THROW() << r.name() << ": unreadable faiss index: " << e.what();
    }
    auto* map = dynamic_cast<faiss::IndexIDMap*>(loaded);
    if (map == nullptr) {
      delete loaded;
      SCAL3R_THROW() << r.name() << ": the faiss index is no IndexIDMap";
    }
    map->own_fields = true;  // the loaded map owns its base index
    index_.reset(map);
    base_.reset();
  }

 private:
  int64_t dimension_;
  std::string description_;
  std::unique_ptr<faiss::Index> base_;  // the index_factory's index (until Load: then index_ owns its own)
  std::unique_ptr<faiss::IndexIDMap> index_;
};

}  // namespace

bool PlaceIndexOptions::Check() const {
  SCAL3R_CHECK_OPTION_GE(dimension, 1);
  return true;
}

std::unique_ptr<PlaceIndex> PlaceIndex::Create(const PlaceIndexOptions& options) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid PlaceIndexOptions";
  return std::make_unique<FaissPlaceIndex>(options);
}

}  // namespace scal3r
