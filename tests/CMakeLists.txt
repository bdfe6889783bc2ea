# Tests mirror the modules. Test data: $MDREG_DATA, default ../shared/data beside the repo.
add_library(mdreg_test_common INTERFACE)
target_include_directories(mdreg_test_common INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_compile_definitions(mdreg_test_common INTERFACE
  MDREG_SOURCE_DIR="${CMAKE_SOURCE_DIR}" MDREG_BINARY_DIR="${CMAKE_BINARY_DIR}")
target_link_libraries(mdreg_test_common INTERFACE GTest::gtest GTest::gtest_main)

# mdreg_add_test(NAME SOURCES... LIBS ...): one GoogleTest executable, discovered by ctest.
function(mdreg_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE mdreg_test_common ${T_LIBS})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin")
endfunction()

# Each tests/<module>/*.cmake adds its tests; one file per component so that nobody's edits
# collide.
file(GLOB _test_fragments ${CMAKE_CURRENT_SOURCE_DIR}/*/*.cmake)
list(SORT _test_fragments)
foreach(_f ${_test_fragments})
  include(${_f})
endforeach()
