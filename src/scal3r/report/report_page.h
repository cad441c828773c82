// Pieces the report page and the live view share (report module internal).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

namespace scal3r {

std::string Base64(const void* data, size_t size);
// The bytes of a base64 text (stops at '=' or a character outside the alphabet).
std::string Base64Decode(const std::string& text);
// Base64Decode read as little-endian float32s (the pages' point and pose arrays).
std::vector<float> Base64DecodeFloats(const std::string& text);

// The pages' style sheet (without <style> tags).
const char* ReportStyle();

// <script> tags holding three.js and its OrbitControls, or "" when the build has no three.js.
std::string EmbeddedThreeJsScripts();

}  // namespace scal3r
