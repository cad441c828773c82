// Small file helpers shared by io/ and exe/.
#pragma once

#include <filesystem>
#include <functional>
#include <ostream>
#include <string>

namespace scal3r {

// Writes `content` to `path` so that a reader never sees a half-written file and an existing file
// is only replaced once the new content is complete: the bytes go to a temporary file in the same
// folder, which is then renamed over `path`. Throws scal3r::Error naming the path on failure.
void WriteFileAtomically(const std::filesystem::path& path, const std::string& content);
// The same for content streamed by `write` (large files need not be held in memory). An
// exception from `write` propagates after the temporary file is removed.
void WriteFileAtomically(const std::filesystem::path& path,
                         const std::function<void(std::ostream&)>& write);

// Reads a whole file. Throws scal3r::Error naming the path when it cannot be opened.
std::string ReadFileToString(const std::filesystem::path& path);

}  // namespace scal3r
