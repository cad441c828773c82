#include "scal3r/render/furniture.h"

#include <zip.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tiny_obj_loader.h>

#include "scal3r/util/logging.h"

namespace scal3r {
namespace render {
namespace {

// Java .properties value unescaping (the subset catalogues use: \\, \:, \=, \uXXXX as UTF-8).
std::string Unescape(const std::string& v) {
  std::string out;
  for (size_t i = 0; i < v.size(); ++i) {
    if (v[i] != '\\' || i + 1 == v.size()) {
      out += v[i];
      continue;
    }
    const char c = v[++i];
    if (c == 'u' && i + 4 < v.size() + 0) {
      const unsigned code = static_cast<unsigned>(std::stoul(v.substr(i + 1, 4), nullptr, 16));
      i += 4;
      if (code < 0x80) {
        out += static_cast<char>(code);
      } else if (code < 0x800) {
        out += static_cast<char>(0xC0 | (code >> 6));
        out += static_cast<char>(0x80 | (code & 0x3F));
      } else {
        out += static_cast<char>(0xE0 | (code >> 12));
        out += static_cast<char>(0x80 | ((code >> 6) & 0x3F));
        out += static_cast<char>(0x80 | (code & 0x3F));
      }
    } else {
      out += c == 'n' ? '\n' : c == 't' ? '\t' : c;
    }
  }
  return out;
}

std::string Directory(const std::string& path) {
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? "" : path.substr(0, slash + 1);
}

}  // namespace

std::shared_ptr<FurnitureCatalog> FurnitureCatalog::Open(const std::filesystem::path& sh3f) {
  int error = 0;
  zip_t* zip = zip_open(sh3f.c_str(), ZIP_RDONLY, &error);
  SCAL3R_THROW_CHECK(zip != nullptr) << sh3f.string() << ": cannot open the furniture catalogue (zip error " << error << ")";
  std::shared_ptr<FurnitureCatalog> c(new FurnitureCatalog());
  c->path_ = sh3f;
  c->zip_ = zip;
  std::stringstream in(c->Read("PluginFurnitureCatalog.properties"));
  std::map<int, std::map<std::string, std::string>> items;
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#' || line[0] == '!') continue;
    const size_t eq = line.find('='), hash = line.find('#');
    if (eq == std::string::npos || hash == std::string::npos || hash > eq) continue;
    const std::string key = line.substr(0, hash);
    char* end = nullptr;
    const long index = std::strtol(line.c_str() + hash + 1, &end, 10);
    if (end != line.c_str() + eq) continue;
    items[static_cast<int>(index)][key] = Unescape(line.substr(eq + 1));
  }
  for (const auto& [index, kv] : items) {
    auto get = [&](const char* key) {
      const auto it = kv.find(key);
      return it == kv.end() ? std::string() : it->second;
    };
    FurnitureEntry e;
    e.id = get("id");
    e.name = get("name");
    e.category = get("category");
    e.creator = get("creator");
    e.model = get("model");
    if (!e.model.empty() && e.model[0] == '/') e.model = e.model.substr(1);
    if (e.model.empty() || get("width").empty() || get("depth").empty() || get("height").empty()) continue;
    e.width_m = std::stod(get("width")) / 100.0;
    e.depth_m = std::stod(get("depth")) / 100.0;
    e.height_m = std::stod(get("height")) / 100.0;
    e.door_or_window = get("doorOrWindow") == "true";
    if (!get("elevation").empty()) e.elevation_m = std::stod(get("elevation")) / 100.0;
    const std::string rotation = get("modelRotation");
    if (!rotation.empty()) {
      std::stringstream r(rotation);
      for (int k = 0; k < 9; ++k) r >> e.model_rotation(k / 3, k % 3);
    }
    c->entries_.push_back(e);
  }
  SCAL3R_THROW_CHECK(!c->entries_.empty()) << sh3f.string() << ": no furniture entries";
  return c;
}

FurnitureCatalog::~FurnitureCatalog() {
  if (zip_ != nullptr) zip_close(static_cast<zip_t*>(zip_));
}

bool FurnitureCatalog::Has(const std::string& name) const {
  return zip_name_locate(static_cast<zip_t*>(zip_), name.c_str(), 0) >= 0;
}

std::string FurnitureCatalog::Read(const std::string& name) const {
  zip_t* zip = static_cast<zip_t*>(zip_);
  const zip_int64_t index = zip_name_locate(zip, name.c_str(), 0);
  SCAL3R_THROW_CHECK(index >= 0) << path_.string() << ": no member '" << name << "'";
  zip_stat_t st;
  zip_stat_init(&st);
  SCAL3R_THROW_CHECK(zip_stat_index(zip, static_cast<zip_uint64_t>(index), 0, &st) == 0) << path_.string() << ": " << name;
  zip_file_t* f = zip_fopen_index(zip, static_cast<zip_uint64_t>(index), 0);
  SCAL3R_THROW_CHECK(f != nullptr) << path_.string() << ": cannot read '" << name << "'";
  std::string data(static_cast<size_t>(st.size), '\0');
  const zip_int64_t got = zip_fread(f, data.data(), st.size);
  zip_fclose(f);
  SCAL3R_THROW_CHECK(got == static_cast<zip_int64_t>(st.size)) << path_.string() << ": truncated '" << name << "'";
  return data;
}

FurnitureModel FurnitureCatalog::Load(size_t i, int texture_size) const {
  SCAL3R_THROW_CHECK(i < entries_.size()) << "furniture entry " << i << " out of range";
  const FurnitureEntry& e = entries_[i];
  const std::string obj = Read(e.model);
  const std::string dir = Directory(e.model);
  // The MTL files the OBJ names, concatenated.
  std::string mtl;
  std::stringstream lines(obj);
  std::string line;
  while (std::getline(lines, line)) {
    if (line.rfind("mtllib", 0) != 0) continue;
    std::string name = line.substr(6);
    name.erase(0, name.find_first_not_of(" \t"));
    while (!name.empty() && (name.back() == '\r' || name.back() == ' ')) name.pop_back();
    if (Has(dir + name)) mtl += Read(dir + name) + "\n";
  }
  tinyobj::ObjReader reader;
  tinyobj::ObjReaderConfig config;
  config.triangulate = true;
  config.vertex_color = false;
  SCAL3R_THROW_CHECK(reader.ParseFromString(obj, mtl, config))
      << path_.string() << ": " << e.model << ": " << reader.Error();
  const tinyobj::attrib_t& a = reader.GetAttrib();
  FurnitureModel m;
  m.entry = e;
  // Materials -> textures.
  const auto& materials = reader.GetMaterials();
  for (const tinyobj::material_t& mat : materials) {
    Texture t;
    t.name = "mesh:" + e.id + ":" + mat.name;
    cv::Mat rgb;
    if (!mat.diffuse_texname.empty() && Has(dir + mat.diffuse_texname)) {
      const std::string bytes = Read(dir + mat.diffuse_texname);
      const cv::Mat encoded(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
      const cv::Mat bgr = cv::imdecode(encoded, cv::IMREAD_COLOR);
      if (!bgr.empty()) {
        cv::Mat small;
        cv::resize(bgr, small, cv::Size(texture_size, texture_size), 0, 0, cv::INTER_AREA);
        cv::cvtColor(small, rgb, cv::COLOR_BGR2RGB);
      }
    }
    if (rgb.empty()) {
      rgb = cv::Mat(texture_size, texture_size, CV_8UC3,
                    cv::Scalar(std::clamp(mat.diffuse[0], 0.0f, 1.0f) * 255.0, std::clamp(mat.diffuse[1], 0.0f, 1.0f) * 255.0,
                               std::clamp(mat.diffuse[2], 0.0f, 1.0f) * 255.0));
    }
    t.rgb.assign(rgb.data, rgb.data + static_cast<size_t>(texture_size) * texture_size * 3);
    m.textures.push_back(std::move(t));
  }
  const int fallback = static_cast<int>(m.textures.size());
  Texture grey;
  grey.name = "mesh:" + e.id + ":default";
  grey.rgb.assign(static_cast<size_t>(texture_size) * texture_size * 3, 180);
  m.textures.push_back(std::move(grey));
  // Triangles, rotated by modelRotation.
  for (const tinyobj::shape_t& shape : reader.GetShapes()) {
    const auto& mesh = shape.mesh;
    for (size_t f = 0; f < mesh.num_face_vertices.size(); ++f) {
      if (mesh.num_face_vertices[f] != 3) continue;
      const int mat = mesh.material_ids.empty() ? -1 : mesh.material_ids[f];
      Eigen::Vector3d p[3];
      Eigen::Vector3d n[3];
      Eigen::Vector2f uv[3];
      bool has_normals = true;
      for (int k = 0; k < 3; ++k) {
        const tinyobj::index_t idx = mesh.indices[3 * f + static_cast<size_t>(k)];
        p[k] = e.model_rotation * Eigen::Vector3d(a.vertices[3 * idx.vertex_index], a.vertices[3 * idx.vertex_index + 1],
                                                  a.vertices[3 * idx.vertex_index + 2]);
        if (idx.normal_index >= 0) {
          n[k] = e.model_rotation * Eigen::Vector3d(a.normals[3 * idx.normal_index], a.normals[3 * idx.normal_index + 1],
                                                    a.normals[3 * idx.normal_index + 2]);
        } else {
          has_normals = false;
        }
        uv[k] = idx.texcoord_index >= 0 ? Eigen::Vector2f(a.texcoords[2 * idx.texcoord_index], 1.0f - a.texcoords[2 * idx.texcoord_index + 1])
                                        : Eigen::Vector2f::Zero();
      }
      if (!has_normals) n[0] = n[1] = n[2] = (p[1] - p[0]).cross(p[2] - p[0]).normalized();
      for (int k = 0; k < 3; ++k) {
        m.positions.push_back(p[k].cast<float>());
        m.normals.push_back(n[k].cast<float>());
        m.uvs.push_back(uv[k]);
      }
      m.material.push_back(mat >= 0 && mat < fallback ? mat : fallback);
    }
  }
  SCAL3R_THROW_CHECK(!m.positions.empty()) << path_.string() << ": " << e.model << ": no triangles";
  // Normalise: the bounding box to width (x) x height (y) x depth (z), Sweet Home 3D's y-up frame
  // with the front towards +z; then to ours: x right, front towards -y, z up.
  Eigen::Vector3f lo = m.positions[0], hi = m.positions[0];
  for (const auto& q : m.positions) {
    lo = lo.cwiseMin(q);
    hi = hi.cwiseMax(q);
  }
  const Eigen::Vector3f size = (hi - lo).cwiseMax(Eigen::Vector3f::Constant(1e-6f));
  const Eigen::Vector3f target(static_cast<float>(e.width_m), static_cast<float>(e.height_m), static_cast<float>(e.depth_m));
  const Eigen::Vector3f scale = target.cwiseQuotient(size);
  for (size_t k = 0; k < m.positions.size(); ++k) {
    const Eigen::Vector3f q = (m.positions[k] - lo).cwiseProduct(scale);  // [0, w] x [0, h] x [0, d]
    m.positions[k] = Eigen::Vector3f(q.x() - 0.5f * target.x(), -(q.z() - 0.5f * target.z()), q.y());
  }
  for (size_t k = 0; k < m.normals.size(); ++k) {
    const Eigen::Vector3f nn = m.normals[k].cwiseQuotient(scale);  // normals transform by the inverse scale
    m.normals[k] = Eigen::Vector3f(nn.x(), -nn.z(), nn.y());
    if (m.normals[k].norm() > 1e-12f) {
      m.normals[k].normalize();
      continue;
    }
    // A zero normal in the file: the face's own (degenerate faces get +z; they cover no pixel).
    const size_t t = k - k % 3;
    const Eigen::Vector3f face = (m.positions[t + 1] - m.positions[t]).cross(m.positions[t + 2] - m.positions[t]);
    m.normals[k] = face.norm() > 1e-20f ? face.normalized() : Eigen::Vector3f::UnitZ();
  }
  return m;
}

}  // namespace render
}  // namespace scal3r
