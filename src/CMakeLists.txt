add_subdirectory(scal3r)
