# mdreg_features3d: FPFH, SHOT352 and SHOT1344 (PCL) on one keypoint set, 3D matching, the
# MD3dR / MD3dUR input sets and the seeded RANSAC rigid fit.
add_library(mdreg_features3d STATIC
  options3d.cpp
  prepare3d.cpp
  parallel3d.cpp
  sorted_tree.cpp
  match3d.cpp
  ransac3d.cpp
  ground_truth.cpp
  near_grid.cpp
  shot_frames.cpp
  pair_features.cpp
)
# Headers are included as "features3d/features3d.hpp" and "estimate.hpp".
target_include_directories(mdreg_features3d PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/.. ${CMAKE_SOURCE_DIR}/eval/include)
target_include_directories(mdreg_features3d SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(mdreg_features3d PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(mdreg_features3d PUBLIC mdreg_core PRIVATE ${PCL_LIBRARIES} TBB::tbb)
# The squared distances must round as FLANN's do (sorted_tree.cpp, near_grid.cpp), the pair features
# as PCL's build computes them (pair_features.cpp).
set_source_files_properties(sorted_tree.cpp near_grid.cpp pair_features.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
