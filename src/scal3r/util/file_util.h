// Small file helpers shared by io/ and exe/.
#pragma once

#include <filesystem>
#include <string>

namespace scal3r {

// Writes `content` to `path` so that a reader never sees a half-written file and an existing file
// is only replaced once the new content is complete: the bytes go to a temporary file in the same
// folder, which is then renamed over `path`. Throws scal3r::Error naming the path on failure.
void WriteFileAtomically(const std::filesystem::path& path, const std::string& content);

// Reads a whole file. Throws scal3r::Error naming the path when it cannot be opened.
std::string ReadFileToString(const std::filesystem::path& path);

}  // namespace scal3r
