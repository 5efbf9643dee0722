# The package's data (the shipped URDFs) and its optional compiled control-law kernels
# (stack/controllers/kernels/laws.cpp), built by scikit-build-core (see pyproject.toml) against
# the Pinocchio, Boost.Python and NumPy of the build environment. Without a working C++
# compiler the kernels are skipped, the install succeeds, and every law runs its Python body.
cmake_minimum_required(VERSION 3.18)
project(stack_laws LANGUAGES NONE)

install(DIRECTORY urdf/ DESTINATION stack/urdf)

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

find_package(Python REQUIRED COMPONENTS Interpreter Development.Module NumPy)

# Pinocchio's wheel (and cmeel-eigen's) install their CMake packages under cmeel.prefix.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
list(APPEND CMAKE_PREFIX_PATH ${CMEEL_PREFIX})

find_package(Eigen3 REQUIRED NO_MODULE)
find_package(pinocchio REQUIRED)
string(REPLACE "." "" PY_XY "${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}")
find_package(Boost REQUIRED COMPONENTS python${PY_XY})

python_add_library(_laws MODULE WITH_SOABI stack/controllers/kernels/laws.cpp)
target_compile_features(_laws PRIVATE cxx_std_17)
target_link_libraries(_laws PRIVATE pinocchio::pinocchio_default Boost::python${PY_XY} Python::NumPy)
# At run time `import pinocchio` has loaded these libraries; the rpath finds them otherwise.
set_target_properties(_laws PROPERTIES INSTALL_RPATH "$ORIGIN/../../../cmeel.prefix/lib")
install(TARGETS _laws DESTINATION stack/controllers/kernels)
