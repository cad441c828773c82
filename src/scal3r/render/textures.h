// Textures for the synthetic worlds: procedural ones (always available, seeded) and photographs
// read at run time from installed Debian packages (never copied into the repository).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "scal3r/render/scene.h"

namespace scal3r {
namespace render {

enum class ProceduralTexture {
  kBrick, kPlaster, kWoodFloor, kWood, kTiles, kCarpet, kFabric, kConcrete, kAsphalt, kRoad, kCrossing,
  kPaving, kGrass, kFacade, kRoof, kMetal, kLeaves, kBark, kCeiling, kLamp
};

// A seeded texture of `size` x `size` pixels; `hue` in [0, 1) shifts the base colour of the kinds
// that vary per object (brick, plaster, fabric, facade, ...). Tileable (the noise wraps).
Texture MakeProceduralTexture(ProceduralTexture kind, int size, uint64_t seed, float hue);

// Photographs of an installed package that fit as textures (JPEG files of at most `max_bytes`), in
// sorted order. Empty when none is installed. Default folder: mate-backgrounds (GPL-2+ photos).
std::vector<std::filesystem::path> FindPhotoTextures(
    const std::filesystem::path& dir = "/usr/share/backgrounds/mate", int64_t max_bytes = 4 << 20);

// A photograph centre-cropped to a square and resized to `size` (area filter). Throws
// scal3r::Error naming the file when it cannot be read.
Texture LoadPhotoTexture(const std::filesystem::path& path, int size);

}  // namespace render
}  // namespace scal3r
