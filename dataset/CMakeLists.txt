# mdreg_core: the data model every tool links (frame, intrinsics, PCD and metadata I/O,
# geometry conventions, noise model, ICP, catalogue).
add_library(mdreg_core STATIC
  src/frame.cpp
  src/fields.cpp
  src/commands.cpp
  src/files.cpp
  src/pcd_io.cpp
  src/metadata.cpp
  src/geometry.cpp
  src/noise.cpp
  src/icp.cpp
  src/synth.cpp
  src/view.cpp
  src/view_command.cpp
  src/catalogue.cpp
  src/catalogue_validate.cpp
  src/h5_checked.cpp
)
target_include_directories(mdreg_core PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/include ${CMAKE_BINARY_DIR}/generated)
target_include_directories(mdreg_core SYSTEM PRIVATE ${PCL_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_compile_definitions(mdreg_core PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(mdreg_core
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
  PRIVATE ${PCL_LIBRARIES} ${HDF5_CXX_LIBRARIES} ${HDF5_LIBRARIES} OpenSSL::Crypto TBB::tbb Threads::Threads
          PkgConfig::TOMLPP)

# The TUM RGB-D / ETH3D import and `export`'s PNGs: their own small library because they use
# libpng (src/png.hpp says why not OpenCV), which mdreg_core (linked by every tool and the Python
# module) does not otherwise need.
add_library(mdreg_tum STATIC src/tum.cpp src/png.cpp)
target_link_libraries(mdreg_tum PUBLIC mdreg_core PRIVATE PNG::PNG)

add_executable(mdreg-dataset src/dataset_main.cpp src/dataset_commands.cpp)
target_link_libraries(mdreg-dataset PRIVATE mdreg_core mdreg_tum CLI11::CLI11 TBB::tbb)

# The schema table (dataset/schema/catalogue.json) compiled in, so the C++ reader checks the
# same table python/mdreg/catalogue.py reads.
set(_schema_json ${CMAKE_CURRENT_SOURCE_DIR}/schema/catalogue.json)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_schema_json})
file(READ ${_schema_json} MDREG_CATALOGUE_SCHEMA_JSON)
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/schema/catalogue_schema_json.hpp.in
  ${CMAKE_BINARY_DIR}/generated/mdreg/catalogue_schema_json.hpp @ONLY)
