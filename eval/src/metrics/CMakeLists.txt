# mdreg_metrics: the registration metrics and the field's protocols, one file per protocol
# (eval/include/mdreg/metrics.hpp, eval/METRICS.md).
add_library(mdreg_metrics STATIC errors.cpp protocols.cpp mdreg.cpp auc.cpp imc.cpp 3dmatch.cpp hpatches.cpp)
target_include_directories(mdreg_metrics PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/.. ${CMAKE_SOURCE_DIR}/eval/include)
target_link_libraries(mdreg_metrics PUBLIC Eigen3::Eigen)
