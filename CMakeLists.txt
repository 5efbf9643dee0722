# The compiled control-law bodies (stack/controllers/laws.cpp), built against the Pinocchio,
# Boost.Python and NumPy of the build environment by scikit-build-core (see pyproject.toml).
cmake_minimum_required(VERSION 3.18)
project(stack_laws LANGUAGES CXX)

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

python_add_library(_laws MODULE WITH_SOABI stack/controllers/laws.cpp)
target_compile_features(_laws PRIVATE cxx_std_17)
target_link_libraries(_laws PRIVATE pinocchio::pinocchio_default Boost::python${PY_XY} Python::NumPy)
# At run time `import pinocchio` has loaded these libraries; the rpath finds them otherwise.
set_target_properties(_laws PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib")
install(TARGETS _laws DESTINATION stack/controllers)
install(DIRECTORY urdf/ DESTINATION stack/urdf)
