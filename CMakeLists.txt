# The package's data (the shipped URDFs) and its optional compiled control-law kernels
# (stack/controllers/kernels/*.cpp, one translation unit per law family: law.hpp), built by scikit-build-core (see pyproject.toml) against
# the Pinocchio, Boost.Python and NumPy of the build environment. Without a working C++
# compiler the kernels are skipped, the install succeeds, and every law runs its Python body.
cmake_minimum_required(VERSION 3.18)
project(stack_laws LANGUAGES NONE)

install(DIRECTORY urdf/ DESTINATION stack/urdf)

# STACK_KERNELS=0 in the environment installs without building them, for a first try in
# seconds (read at every configure, never cached, so the next plain install builds them again)
if(DEFINED ENV{STACK_KERNELS} AND "$ENV{STACK_KERNELS}" MATCHES "^(0|OFF|off|NO|no|FALSE|false)$")
  message(STATUS "pin-urdf-stack: STACK_KERNELS=$ENV{STACK_KERNELS}: the compiled kernels are "
          "not built; every law runs its Python body")
  # why, for the run header (stack/controllers/kernels/__init__.py reads it)
  file(WRITE "${CMAKE_BINARY_DIR}/_no_kernels.py"
       "REASON = \"the compiled kernels were not built (installed with STACK_KERNELS=$ENV{STACK_KERNELS}); reinstall without it to build them: pip install -e .\"\n")
  install(FILES "${CMAKE_BINARY_DIR}/_no_kernels.py" DESTINATION stack/controllers/kernels)
  return()
endif()

include(CheckLanguage)
check_language(CXX)  # compiles a test program: a compiler that cannot run counts as none
if(NOT CMAKE_CXX_COMPILER)
  message(WARNING
    "pin-urdf-stack: no working C++ compiler, so the compiled control-law kernels were not "
    "built; every law runs its Python body (same results, slower). Install g++ and reinstall "
    "to build them.")
  return()
endif()
enable_language(CXX)

# A kernel kept by an earlier full build (below) and valid for these sources: the build backend
# (build_backend/stack_backend.py, by the rule in build_backend/kernel_cache.py) passes it, and
# then has not installed Pinocchio, ProxQP or NumPy into the build environment, so it is
# installed before anything looks for them. Read once and dropped from CMake's cache, so a later
# configure that is not given it compiles.
set(CACHED_KERNEL "${STACK_CACHED_KERNEL}")
unset(STACK_CACHED_KERNEL CACHE)
if(CACHED_KERNEL)
  message(STATUS "pin-urdf-stack: compiled kernels unchanged since the last build: reused ${CACHED_KERNEL}")
  install(FILES "${CACHED_KERNEL}" DESTINATION stack/controllers/kernels)
  return()
endif()

find_package(Python REQUIRED COMPONENTS Interpreter Development.Module NumPy)

# Pinocchio's wheel (and cmeel-eigen's) install their CMake packages under cmeel.prefix.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
list(APPEND CMAKE_PREFIX_PATH ${CMEEL_PREFIX})

find_package(Eigen3 REQUIRED NO_MODULE)
find_package(pinocchio REQUIRED)
# ProxQP's dense solver (the QP laws' kernels) is header-only: its headers from the proxsuite
# wheel of the build (its CMake package is not used: it asks for cereal, which only its
# serialisation needs), and its version from them for the cache key below
find_path(PROXSUITE_INCLUDE_DIR proxsuite/proxqp/dense/dense.hpp PATHS "${CMEEL_PREFIX}/include"
          REQUIRED NO_DEFAULT_PATH)
file(STRINGS "${PROXSUITE_INCLUDE_DIR}/proxsuite/config.hpp" PROXSUITE_VERSION_LINE
     REGEX "#define PROXSUITE_VERSION \"")
# eiquadprog's wheel (a runtime dependency, and a kernel build requirement): the collision-row
# QPs' active-set solver (active_set.cpp)
find_package(eiquadprog REQUIRED)
string(REPLACE "." "" PY_XY "${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}")
find_package(Boost REQUIRED COMPONENTS python${PY_XY})
# crocoddyl's wheel (a runtime dependency, and a kernel build requirement) for the mpc law's
# solve (mpc.cpp); without it the kernels build without that one, and the law runs in Python
find_package(crocoddyl QUIET)
if(crocoddyl_FOUND)
  set(CROCODDYL_KEY "${crocoddyl_VERSION}")
else()
  message(STATUS "pin-urdf-stack: crocoddyl's CMake package not found: the mpc law's solve "
          "is not compiled (it runs in Python)")
  set(CROCODDYL_KEY "none")
endif()

# One build per source and toolchain: a reinstall (each in a fresh isolated environment, so
# CMake's own build tree cannot be reused) takes the kernel built last time when nothing it
# depends on has changed. The key covers the kernel sources and this file (their digest, by
# build_backend/kernel_cache.py: each file's name and hash, so an added or removed file counts
# too), the Python ABI, the compiler, its flags and the versions of Pinocchio, ProxQP, Eigen,
# Boost, crocoddyl and eiquadprog.
set(KERNEL_DIR "${CMAKE_SOURCE_DIR}/stack/controllers/kernels")
# (the longest to compile first: Ninja starts them in this order)
set(KERNEL_SOURCES qp.cpp consistency.cpp task.cpp cascade.cpp law.cpp adaptive.cpp qp_laws.cpp
    collision.cpp active_set.cpp module.cpp joint.cpp)
if(crocoddyl_FOUND)
  list(INSERT KERNEL_SOURCES 1 mpc.cpp)
endif()
list(TRANSFORM KERNEL_SOURCES PREPEND "${KERNEL_DIR}/")
execute_process(
  COMMAND "${Python_EXECUTABLE}" "${CMAKE_SOURCE_DIR}/build_backend/kernel_cache.py" digest
          "${CMAKE_SOURCE_DIR}"
  OUTPUT_VARIABLE SOURCES_DIGEST OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
string(TOUPPER "${CMAKE_BUILD_TYPE}" BUILD_TYPE_UPPER)
string(SHA256 KERNEL_KEY "${SOURCES_DIGEST};${Python_SOABI};${CMAKE_CXX_COMPILER_ID};${CMAKE_CXX_COMPILER_VERSION};${pinocchio_VERSION};${PROXSUITE_VERSION_LINE};${Eigen3_VERSION};${Boost_VERSION};${CROCODDYL_KEY};${eiquadprog_VERSION};${CMAKE_BUILD_TYPE};${CMAKE_CXX_FLAGS};${CMAKE_CXX_FLAGS_${BUILD_TYPE_UPPER}}")
string(SUBSTRING "${KERNEL_KEY}" 0 16 KERNEL_KEY)
set(KERNEL_CACHE "${CMAKE_SOURCE_DIR}/build/kernel-cache/${KERNEL_KEY}" CACHE INTERNAL "")
set(KERNEL_FILE "_laws.${Python_SOABI}${CMAKE_SHARED_MODULE_SUFFIX}")

# what the kept kernel's manifest says (build_backend/kernel_cache.py reads it)
string(REGEX REPLACE ".*\"([^\"]+)\".*" "\\1" PROXSUITE_VERSION "${PROXSUITE_VERSION_LINE}")
string(CONCAT MANIFEST_JSON "{\n"
       "  \"sources\": \"${SOURCES_DIGEST}\",\n"
       "  \"file\": \"${KERNEL_FILE}\",\n"
       "  \"pinocchio\": \"${pinocchio_VERSION}\",\n"
       "  \"proxsuite\": \"${PROXSUITE_VERSION}\",\n"
       "  \"eigen\": \"${Eigen3_VERSION}\",\n"
       "  \"boost\": \"${Boost_VERSION}\",\n"
       "  \"crocoddyl\": \"${CROCODDYL_KEY}\",\n"
       "  \"eiquadprog\": \"${eiquadprog_VERSION}\",\n"
       "  \"compiler\": \"${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}\"\n"
       "}\n")
file(WRITE "${CMAKE_BINARY_DIR}/kernel-manifest.json" "${MANIFEST_JSON}")

if(EXISTS "${KERNEL_CACHE}/${KERNEL_FILE}")  # the same full key: kept by a build before manifests
  message(STATUS "pin-urdf-stack: compiled kernels unchanged since the last build: reused from ${KERNEL_CACHE}")
  file(WRITE "${KERNEL_CACHE}/manifest.json" "${MANIFEST_JSON}")
  install(FILES "${KERNEL_CACHE}/${KERNEL_FILE}" DESTINATION stack/controllers/kernels)
  return()
endif()

# One translation unit per law family, compiled in parallel: ProxQP's solver (qp_laws.cpp)
# and Pinocchio's visitors (task.cpp, adaptive.cpp) no longer build in one cc1plus. The jobs
# run at once are the machine's cores, fewer when its free memory would not hold that many
# (a unit peaks at about KERNEL_JOB_MB; Ninja's job pool, which scikit-build-core uses)
python_add_library(_laws MODULE WITH_SOABI ${KERNEL_SOURCES})
target_compile_features(_laws PRIVATE cxx_std_17)
target_include_directories(_laws PRIVATE "${PROXSUITE_INCLUDE_DIR}")
# (pinocchio_collision: coal's distances for the QP laws' collision rows, collision.cpp)
target_link_libraries(_laws PRIVATE pinocchio::pinocchio_default pinocchio::pinocchio_collision
                      eiquadprog::eiquadprog Boost::python${PY_XY} Python::NumPy)
if(crocoddyl_FOUND)
  target_compile_definitions(_laws PRIVATE STACK_WITH_CROCODDYL)
  target_link_libraries(_laws PRIVATE crocoddyl::crocoddyl)
endif()
set(KERNEL_JOB_MB 1500)
cmake_host_system_information(RESULT CORES QUERY NUMBER_OF_LOGICAL_CORES)
cmake_host_system_information(RESULT FREE_MB QUERY AVAILABLE_PHYSICAL_MEMORY)
math(EXPR KERNEL_JOBS "${FREE_MB} / ${KERNEL_JOB_MB}")
if(KERNEL_JOBS GREATER CORES)
  set(KERNEL_JOBS ${CORES})
endif()
if(KERNEL_JOBS LESS 1)
  set(KERNEL_JOBS 1)
endif()
message(STATUS "pin-urdf-stack: compiling the kernels, ${KERNEL_JOBS} units at a time "
        "(${CORES} cores, ${FREE_MB} MB free)")
set_property(GLOBAL APPEND PROPERTY JOB_POOLS stack_kernels=${KERNEL_JOBS})
set_target_properties(_laws PROPERTIES JOB_POOL_COMPILE stack_kernels)
# At run time `import pinocchio` has loaded these libraries; the rpath finds them otherwise.
set_target_properties(_laws PROPERTIES INSTALL_RPATH "$ORIGIN/../../../cmeel.prefix/lib")
install(TARGETS _laws DESTINATION stack/controllers/kernels)
# keep the file as installed (its rpath set, stripped as scikit-build-core installs it) for the
# next build, with its manifest (what kernel_cache.py checks: the sources' digest, the file's
# name, the versions it was built with): each written under another name, then renamed, the
# manifest last, so a kept file is always whole and a manifest always names a whole file
set(INSTALLED "\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/stack/controllers/kernels/${KERNEL_FILE}")
install(CODE "
  file(MAKE_DIRECTORY \"${KERNEL_CACHE}\")
  execute_process(COMMAND \"${CMAKE_COMMAND}\" -E copy \"${INSTALLED}\" \"${KERNEL_CACHE}/${KERNEL_FILE}.part\"
                  COMMAND_ERROR_IS_FATAL ANY)
  file(RENAME \"${KERNEL_CACHE}/${KERNEL_FILE}.part\" \"${KERNEL_CACHE}/${KERNEL_FILE}\")
  execute_process(COMMAND \"${CMAKE_COMMAND}\" -E copy \"${CMAKE_BINARY_DIR}/kernel-manifest.json\" \"${KERNEL_CACHE}/manifest.json.part\"
                  COMMAND_ERROR_IS_FATAL ANY)
  file(RENAME \"${KERNEL_CACHE}/manifest.json.part\" \"${KERNEL_CACHE}/manifest.json\")
")
