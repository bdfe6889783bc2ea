# capture module (issue 4): mdreg-capture and its backends. Depends on mdreg_core only (never eval).
find_package(PkgConfig REQUIRED)
pkg_check_modules(FREENECT REQUIRED IMPORTED_TARGET libfreenect)
pkg_check_modules(OPENNI2 REQUIRED IMPORTED_TARGET libopenni2)

add_library(mdreg_capture STATIC
  src/source.cpp
  src/replay_source.cpp
  src/freenect_source.cpp
  src/openni2_source.cpp
  src/kinect_model.cpp
  src/scene.cpp
  src/recorder.cpp
  src/daemon.cpp
)
target_include_directories(mdreg_capture PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_include_directories(mdreg_capture SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(mdreg_capture PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(mdreg_capture
  PUBLIC mdreg_core Threads::Threads
  PRIVATE ${PCL_LIBRARIES} PkgConfig::FREENECT PkgConfig::OPENNI2 ${CMAKE_DL_LIBS})

add_executable(mdreg-capture src/main.cpp)
target_link_libraries(mdreg-capture PRIVATE mdreg_capture CLI11::CLI11)

# tools/make-fakenect-dump: organized PCD frames -> fakenect dump (INDEX.txt, r-*.ppm, d-*.pgm, a-*).
add_executable(make-fakenect-dump ${CMAKE_SOURCE_DIR}/tools/make-fakenect-dump/make_fakenect_dump.cpp)
target_link_libraries(make-fakenect-dump PRIVATE mdreg_capture CLI11::CLI11)

# OpenNI2 driver plugin presenting recorded PCD frames as a device (tests of the openni2 backend).
# Built into lib/openni2_replay/ (Debian's OpenNI2 loads lib*.so.0 from its Repository directory).
add_library(mdreg_openni2_replay SHARED openni2_replay/mdreg_replay_driver.cpp)
target_link_libraries(mdreg_openni2_replay PRIVATE mdreg_core PkgConfig::OPENNI2 Threads::Threads)
target_include_directories(mdreg_openni2_replay PRIVATE /usr/include/openni2)
set_target_properties(mdreg_openni2_replay PROPERTIES
  OUTPUT_NAME mdreg_replay
  SOVERSION 0
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib/openni2_replay
  CXX_VISIBILITY_PRESET default)
