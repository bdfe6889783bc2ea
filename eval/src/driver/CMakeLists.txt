# The evaluator library (configuration, orchestration, results) and mdreg-eval.
add_library(mdreg_eval STATIC config.cpp evaluator.cpp results_io.cpp)
target_include_directories(mdreg_eval PUBLIC ${CMAKE_SOURCE_DIR}/eval/include ${CMAKE_SOURCE_DIR}/eval/src)
target_include_directories(mdreg_eval SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
target_link_libraries(mdreg_eval PUBLIC mdreg_core mdreg_features2d mdreg_features3d mdreg_fusion mdreg_measures
  PRIVATE TBB::tbb PkgConfig::TOMLPP ${HDF5_CXX_LIBRARIES} ${HDF5_LIBRARIES})

add_executable(mdreg-eval eval_main.cpp omp_inline.cpp)
target_link_libraries(mdreg-eval PRIVATE mdreg_eval CLI11::CLI11 ${CMAKE_DL_LIBS})
# omp_inline.cpp's GOMP_parallel must be in the dynamic symbol table to interpose libgomp's.
target_link_options(mdreg-eval PRIVATE "LINKER:--export-dynamic-symbol=GOMP_parallel")

# tools/bench/eval/threads.sh builds it: the 1 -> 2 thread speed-up in alternating pairs.
add_executable(mdreg-eval-threads-bench EXCLUDE_FROM_ALL threads_bench.cpp omp_inline.cpp)
target_link_libraries(mdreg-eval-threads-bench PRIVATE mdreg_eval CLI11::CLI11 ${CMAKE_DL_LIBS})
target_link_options(mdreg-eval-threads-bench PRIVATE "LINKER:--export-dynamic-symbol=GOMP_parallel")
