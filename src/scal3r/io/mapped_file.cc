#include "scal3r/io/mapped_file.h"

#include <cerrno>
#include <cstring>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "scal3r/util/logging.h"

namespace scal3r {

std::shared_ptr<const MappedFile> MappedFile::Open(const std::filesystem::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  SCAL3R_THROW_CHECK(fd >= 0) << "cannot open " << path.string() << ": " << std::strerror(errno);
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    SCAL3R_THROW() << "cannot read " << path.string() << ": not a regular file";
  }
  std::shared_ptr<MappedFile> file(new MappedFile());
  file->name_ = path.string();
  file->size_ = static_cast<size_t>(st.st_size);
  if (file->size_ > 0) {
    void* addr = ::mmap(nullptr, file->size_, PROT_READ, MAP_PRIVATE, fd, 0);
    const int mmap_errno = errno;
    ::close(fd);
    SCAL3R_THROW_CHECK(addr != MAP_FAILED)
        << "cannot map " << path.string() << ": " << std::strerror(mmap_errno);
    file->data_ = static_cast<const uint8_t*>(addr);
    file->mapped_ = true;
  } else {
    ::close(fd);
  }
  return file;
}

std::shared_ptr<const MappedFile> MappedFile::FromBytes(const void* data, size_t size,
                                                        const std::string& name) {
  std::shared_ptr<MappedFile> file(new MappedFile());
  file->name_ = name;
  file->size_ = size;
  file->owned_.reset(new uint8_t[size > 0 ? size : 1]);
  if (size > 0) std::memcpy(file->owned_.get(), data, size);
  file->data_ = file->owned_.get();
  return file;
}

MappedFile::~MappedFile() {
  if (mapped_) ::munmap(const_cast<uint8_t*>(data_), size_);
}

}  // namespace scal3r
