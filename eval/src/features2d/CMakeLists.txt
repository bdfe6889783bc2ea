# mdreg_features2d: SIFT, SURF, ORB, BRISK features, 2D matching and the robust 2D motion fit.
add_library(mdreg_features2d STATIC
  features2d.cpp
  match2d.cpp
  ransac2d.cpp
  pose2d.cpp
)
# Headers are included as "features2d/features2d.hpp", "surf/surf.hpp" and "estimate.hpp".
target_include_directories(mdreg_features2d PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/.. ${CMAKE_SOURCE_DIR}/eval/include)
target_include_directories(mdreg_features2d SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(mdreg_features2d PUBLIC
  mdreg_core mdreg_features3d opencv_core opencv_imgproc opencv_features2d opencv_calib3d)
# SURF is written in this project (eval/src/surf, added after this directory).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/../surf/CMakeLists.txt)
  target_link_libraries(mdreg_features2d PUBLIC mdreg_surf)
  target_compile_definitions(mdreg_features2d PUBLIC MDREG_HAVE_SURF=1)
endif()

# Accuracy/cost sweep on a real frame (not built by default): see the file header.
add_executable(mdreg-features2d-bench EXCLUDE_FROM_ALL features2d_bench.cpp)
target_link_libraries(mdreg-features2d-bench PRIVATE mdreg_measures mdreg_features2d)
