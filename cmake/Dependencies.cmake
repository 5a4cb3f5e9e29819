# Every dependency is a Debian 12 package (scripts/install-deps installs them).

find_package(Threads REQUIRED)
find_package(TBB 2021 REQUIRED)
find_package(fmt 9 REQUIRED)

# xsimd 8.1's exported target links a target named `xtl` that its config never finds.
find_package(xtl QUIET)
if(NOT TARGET xtl)
  add_library(xtl INTERFACE IMPORTED)
endif()
find_package(xsimd 8 REQUIRED)

find_package(CLI11 2 REQUIRED)
find_package(tomlplusplus 3 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(embree 3 REQUIRED)
# MuJoCo's config needs the OpenGL headers (libgl-dev). Debian's 2.2.2 package also exports
# /usr/include/libqhull_r/, which nothing it installs provides and its public headers never
# include; CMake refuses a target with a missing include directory, so drop the missing ones.
find_package(mujoco 2.2 REQUIRED)
get_target_property(_mujoco_includes mujoco::mujoco INTERFACE_INCLUDE_DIRECTORIES)
set(_mujoco_existing)
foreach(_dir IN LISTS _mujoco_includes)
  if(EXISTS "${_dir}")
    list(APPEND _mujoco_existing "${_dir}")
  endif()
endforeach()
set_target_properties(mujoco::mujoco PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_mujoco_existing}")

if(MAS_BUILD_TESTS OR MAS_BUILD_BENCH)
  find_package(Eigen3 3.4 REQUIRED NO_MODULE)
endif()
if(MAS_BUILD_TESTS)
  find_package(doctest REQUIRED)
  find_path(RANDOM123_INCLUDE_DIR Random123/philox.h REQUIRED)
  add_library(random123 INTERFACE IMPORTED)
  set_target_properties(random123 PROPERTIES INTERFACE_INCLUDE_DIRECTORIES ${RANDOM123_INCLUDE_DIR})
endif()
if(MAS_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  # oneDNN, bench_nn's peer; Debian builds it on OpenMP, whose thread count the bench sets.
  # Debian's dnnl-config.cmake also demands OpenCL's headers (for its GPU runtime, unused
  # here), so the library and headers are found directly.
  find_library(DNNL_LIBRARY dnnl REQUIRED)
  find_path(DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp REQUIRED)
  add_library(onednn INTERFACE IMPORTED)
  set_target_properties(onednn PROPERTIES INTERFACE_INCLUDE_DIRECTORIES ${DNNL_INCLUDE_DIR}
                                          INTERFACE_LINK_LIBRARIES ${DNNL_LIBRARY})
  find_package(OpenMP REQUIRED)
endif()

# The masbatch module: Debian's python3-dev, python3-numpy and pybind11-dev, for Debian's
# python3 unless -DPython_EXECUTABLE names another (PATH may lead to a pyenv or venv python
# that cannot import what Debian installs). Its libraries link the project's static ones into
# a shared object, so those are built position-independent.
set(MAS_PYTHON_MODULE OFF)
if(MAS_BUILD_PYTHON)
  if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python_EXECUTABLE /usr/bin/python3)
  endif()
  find_package(Python 3.9 COMPONENTS Interpreter Development.Module NumPy)
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 2.10 CONFIG QUIET)
  if(Python_FOUND AND Python_NumPy_FOUND AND pybind11_FOUND)
    set(MAS_PYTHON_MODULE ON)
    set(CMAKE_POSITION_INDEPENDENT_CODE ON)
  else()
    message(STATUS "masbatch (Python) not built: needs python3-dev, python3-numpy and pybind11-dev")
  endif()
endif()

# `mpirun mas sweep`: Debian's libopenmpi-dev (and openmpi-bin to launch it).
set(MAS_MPI OFF)
if(MAS_WITH_MPI)
  enable_language(C)  # FindMPI checks the C bindings with the C compiler
  find_package(MPI COMPONENTS C)
  if(MPI_C_FOUND)
    set(MAS_MPI ON)
  else()
    message(STATUS "mas sweep without MPI: needs libopenmpi-dev")
  endif()
endif()
