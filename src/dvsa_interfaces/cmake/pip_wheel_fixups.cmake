# Workarounds for building against the ROS 2 Jazzy wheels from PyPI (ros-jazzy-*).
#
# CMakeLists.txt includes this file only when scikit-build-core drives the build (SKBUILD
# defined), when no ROS environment is sourced (AMENT_PREFIX_PATH unset), or when std_msgs'
# exported target carries the wheels' /opt/python/cpXY-cpXY include dirs. On a normal ROS 2
# install, sourced, it is never included; and even when included, each function below only
# acts when it finds the wheel layout / include dirs that do not exist.
#
# 1. dvsa_pip_wheel_prefix_paths(): the wheels put ament's share/ under the Python prefix
#    that holds the ament_package module (the venv, or pip's build environment), and
#    nothing sets AMENT_PREFIX_PATH / CMAKE_PREFIX_PATH to it. Without them:
#    "No 'rosidl_typesupport_c' found".
# 2. dvsa_pip_wheel_fix_include_dirs(): the wheels' exported CMake targets (the
#    *__rosidl_generator_py ones) carry the include dirs of their manylinux build machine,
#    /opt/python/cpXY-cpXY/include/pythonX.Y and .../site-packages/numpy/_core/include,
#    which do not exist here; replace them with this Python's and NumPy's include dirs.

macro(dvsa_pip_wheel_prefix_paths)
  if(NOT Python3_EXECUTABLE)
    find_package(Python3 REQUIRED COMPONENTS Interpreter)
  endif()
  execute_process(
    COMMAND "${Python3_EXECUTABLE}" -c
      "import os, ament_package; print(os.path.realpath(os.path.join(os.path.dirname(ament_package.__file__), os.pardir, os.pardir, os.pardir, os.pardir)))"
    OUTPUT_VARIABLE _dvsa_wheel_prefix
    OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE _dvsa_wheel_rc
    ERROR_QUIET)
  if(_dvsa_wheel_rc EQUAL 0 AND IS_DIRECTORY "${_dvsa_wheel_prefix}/share/ament_cmake_core/cmake")
    message(STATUS "dvsa: ROS wheels' prefix ${_dvsa_wheel_prefix} (from ament_package)")
    if(DEFINED ENV{AMENT_PREFIX_PATH} AND NOT "$ENV{AMENT_PREFIX_PATH}" STREQUAL "")
      set(ENV{AMENT_PREFIX_PATH} "${_dvsa_wheel_prefix}:$ENV{AMENT_PREFIX_PATH}")
    else()
      set(ENV{AMENT_PREFIX_PATH} "${_dvsa_wheel_prefix}")
    endif()
    list(PREPEND CMAKE_PREFIX_PATH "${_dvsa_wheel_prefix}")
  endif()
  unset(_dvsa_wheel_prefix)
  unset(_dvsa_wheel_rc)
endmacro()

function(dvsa_pip_wheel_fix_include_dirs)
  if(CMAKE_VERSION VERSION_LESS 3.21)
    message(WARNING "dvsa: CMake < 3.21 cannot list imported targets; include dirs not fixed")
    return()
  endif()
  get_property(_targets DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_fixed "")
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_new "")
    set(_changed FALSE)
    foreach(_d IN LISTS _dirs)
      if(_d MATCHES "^/opt/python/cp[0-9]+-cp[0-9]+[^/]*/" AND NOT EXISTS "${_d}")
        if(NOT Python3_INCLUDE_DIRS OR NOT Python3_NumPy_INCLUDE_DIRS)
          find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
        endif()
        set(_changed TRUE)
        if(_d MATCHES "/numpy/")
          list(APPEND _new ${Python3_NumPy_INCLUDE_DIRS})
        elseif(_d MATCHES "/include/python")
          list(APPEND _new ${Python3_INCLUDE_DIRS})
        endif()  # anything else under /opt/python is dropped
      else()
        list(APPEND _new "${_d}")
      endif()
    endforeach()
    if(_changed)
      list(REMOVE_DUPLICATES _new)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new}")
      list(APPEND _fixed ${_t})
    endif()
  endforeach()
  if(_fixed)
    list(LENGTH _fixed _n)
    message(STATUS "dvsa: replaced manylinux include dirs of ${_n} imported targets from the ROS wheels")
  endif()
endfunction()
