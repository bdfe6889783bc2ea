mdreg_add_test(mdreg_dataset_test
  SOURCES ${CMAKE_CURRENT_LIST_DIR}/geometry_test.cpp ${CMAKE_CURRENT_LIST_DIR}/noise_test.cpp
          ${CMAKE_CURRENT_LIST_DIR}/pcd_io_test.cpp ${CMAKE_CURRENT_LIST_DIR}/catalogue_test.cpp
  LIBS mdreg_core)
# The command line end to end: real data, bad input, a killed writer.
add_test(NAME mdreg_dataset_cli COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/dataset_cli_test.sh)
set_tests_properties(mdreg_dataset_cli PROPERTIES
  ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin;MDREG_SOURCE_DIR=${CMAKE_SOURCE_DIR}" TIMEOUT 300)
