# Modules in layer order: util -> geometry -> io -> {backend, mapping, eval} -> nn -> pipeline/train -> exe.
add_subdirectory(util)
add_subdirectory(geometry)
add_subdirectory(io)
add_subdirectory(backend)
add_subdirectory(mapping)
add_subdirectory(eval)
add_subdirectory(nn)
add_subdirectory(exe)
