# C++ descriptor plugins (eval/PLUGINS.md): the in-tree AKAZE plugin through mdreg-eval, one built
# against another interface version, which must be refused, and plugins that crash, exit or hang,
# which run in worker processes of their own (plugin_host_test, plugin_isolation_test.sh).
if(TARGET mdreg-eval AND TARGET mdreg_akaze)
  add_library(mdreg_wrong_version_plugin MODULE ${CMAKE_CURRENT_LIST_DIR}/plugin_wrong_version.cpp)
  target_include_directories(mdreg_wrong_version_plugin PRIVATE ${CMAKE_SOURCE_DIR}/eval/include)
  set_target_properties(mdreg_wrong_version_plugin PROPERTIES CXX_VISIBILITY_PRESET hidden PREFIX "lib")
  # Plugins that crash, abort, exit(0) or hang on chosen calls (bad_plugin.cpp), for the isolation test.
  foreach(_bad segv abort exit0 hang)
    string(TOUPPER ${_bad} _bad_name)
    add_library(mdreg_bad_${_bad}_plugin MODULE ${CMAKE_CURRENT_LIST_DIR}/bad_plugin.cpp)
    target_include_directories(mdreg_bad_${_bad}_plugin PRIVATE ${CMAKE_SOURCE_DIR}/eval/include)
    target_include_directories(mdreg_bad_${_bad}_plugin SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
    target_link_libraries(mdreg_bad_${_bad}_plugin PRIVATE opencv_core opencv_imgproc opencv_features2d)
    target_compile_definitions(mdreg_bad_${_bad}_plugin PRIVATE BAD_NAME="${_bad_name}" BAD_MODE="${_bad}")
    set_target_properties(mdreg_bad_${_bad}_plugin PROPERTIES CXX_VISIBILITY_PRESET hidden PREFIX "lib")
  endforeach()
  mdreg_add_test(plugin_host_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/plugin_host_test.cpp
    LIBS mdreg_plugin_host mdreg_core ${CMAKE_DL_LIBS})
  target_compile_definitions(plugin_host_test PRIVATE MDREG_AKAZE_PLUGIN="$<TARGET_FILE:mdreg_akaze>"
    MDREG_WRONG_VERSION_PLUGIN="$<TARGET_FILE:mdreg_wrong_version_plugin>"
    MDREG_TEST_PLUGIN_LIB_DIR="${CMAKE_BINARY_DIR}/lib")
  add_dependencies(plugin_host_test mdreg-plugin-worker mdreg_akaze mdreg_bad_segv_plugin mdreg_bad_abort_plugin
    mdreg_bad_exit0_plugin mdreg_bad_hang_plugin)
  add_test(NAME mdreg_plugin_isolation COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/plugin_isolation_test.sh)
  set_tests_properties(mdreg_plugin_isolation PROPERTIES
    ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin;MDREG_LIB=${CMAKE_BINARY_DIR}/lib;MDREG_SOURCE_DIR=${CMAKE_SOURCE_DIR};MDREG_PYTHON=${Python_EXECUTABLE}"
    TIMEOUT 900)
  add_test(NAME mdreg_plugin_cli COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/plugin_cli_test.sh)
  set_tests_properties(mdreg_plugin_cli PROPERTIES
    ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin;MDREG_LIB=${CMAKE_BINARY_DIR}/lib;MDREG_SOURCE_DIR=${CMAKE_SOURCE_DIR};MDREG_PYTHON=${Python_EXECUTABLE}"
    TIMEOUT 600)
endif()
