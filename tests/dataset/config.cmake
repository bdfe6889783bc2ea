# mdreg-dataset --dump-config / --config: round trip, command line wins, strict keys and values.
add_test(NAME mdreg_dataset_config COMMAND bash ${CMAKE_CURRENT_LIST_DIR}/dataset_config_test.sh)
set_tests_properties(mdreg_dataset_config PROPERTIES
  ENVIRONMENT "MDREG_BIN=${CMAKE_BINARY_DIR}/bin;MDREG_SOURCE_DIR=${CMAKE_SOURCE_DIR}" TIMEOUT 300)
