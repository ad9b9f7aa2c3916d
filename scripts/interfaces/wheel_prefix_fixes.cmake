# Injected by scripts/build_interfaces.sh (-DCMAKE_PROJECT_INCLUDE=...) when pack_interfaces is
# built against the ROS 2 PyPI wheels instead of a ROS install; a colcon workspace does not need it.
#
# The wheels' exported CMake targets name include folders of the machine they were built on
# (e.g. that machine's Python headers), which CMake rejects at generate time as non-existent.
# At the end of the top-level directory, every imported target loses the include folders that do
# not exist here. Needs CMake >= 3.19 (cmake_language(DEFER)).
function(_pack_drop_missing_include_dirs)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _pack_drop_missing_include_dirs)
