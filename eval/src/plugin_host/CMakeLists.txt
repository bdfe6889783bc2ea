# Plugins in worker processes (eval/PLUGINS.md "What a failing plugin costs"):
# mdreg_plugin_wire, the messages and the worker's loop (descriptor.hpp and nlohmann::json only);
# mdreg_plugin_host, mdreg's side (the pool of workers); mdreg-plugin-worker, the worker of a
# C++ plugin library.
add_library(mdreg_plugin_wire STATIC protocol.cpp)
target_include_directories(mdreg_plugin_wire PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/.. ${CMAKE_SOURCE_DIR}/eval/include)
target_link_libraries(mdreg_plugin_wire PUBLIC nlohmann_json::nlohmann_json Threads::Threads)

add_library(mdreg_plugin_host STATIC supervisor.cpp)
target_link_libraries(mdreg_plugin_host PUBLIC mdreg_plugin_wire mdreg_core PRIVATE ${CMAKE_DL_LIBS})

add_executable(mdreg-plugin-worker worker_main.cpp)
target_link_libraries(mdreg-plugin-worker PRIVATE mdreg_plugin_wire ${CMAKE_DL_LIBS})
