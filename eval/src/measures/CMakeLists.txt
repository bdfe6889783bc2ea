# mdreg_measures: the registry of measures (built-ins and plugins) and one file per built-in
# descriptor or vote. Adding one: its file here (picked up by the glob), and its function's
# declaration and entry in builtins.cpp. The votes call the fusion library, which names measures
# through this registry: the two static libraries link each other (CMake repeats them).
file(GLOB _measure_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(mdreg_measures STATIC ${_measure_sources})
target_include_directories(mdreg_measures PUBLIC ${CMAKE_SOURCE_DIR}/eval/include ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_include_directories(mdreg_measures SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(mdreg_measures PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(mdreg_measures PUBLIC mdreg_core mdreg_features2d mdreg_features3d mdreg_surf mdreg_plugin_host mdreg_fusion
  PRIVATE ${PCL_LIBRARIES} opencv_features2d ${CMAKE_DL_LIBS})
