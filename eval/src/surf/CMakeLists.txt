# mdreg_surf: SURF (Bay et al. 2008) in our own code; Debian's OpenCV has no xfeatures2d.
# Include as "surf/surf.hpp".
add_library(mdreg_surf STATIC surf.cpp)
target_include_directories(mdreg_surf PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(mdreg_surf PUBLIC opencv_core mdreg_core PRIVATE opencv_imgproc)
