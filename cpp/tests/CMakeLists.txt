find_package(Catch2 2 CONFIG REQUIRED)
# Catch2's main, compiled once for every test executable (it is the slowest file to build).
add_library(rigidseg_test_main OBJECT test_main.cpp)
target_link_libraries(rigidseg_test_main PRIVATE Catch2::Catch2)
# One executable per stage; each registers with ctest.
function(rigidseg_cpp_test name)
  add_executable(${name} ${name}.cpp $<TARGET_OBJECTS:rigidseg_test_main>)
  target_link_libraries(${name} PRIVATE rigidseg_core Catch2::Catch2)
  add_test(NAME ${name} COMMAND ${name})
endfunction()
rigidseg_cpp_test(test_rigid)
rigidseg_cpp_test(test_motion)
rigidseg_cpp_test(test_spectral)
rigidseg_cpp_test(test_mesh)
rigidseg_cpp_test(test_mesh_io)
rigidseg_cpp_test(test_register)
rigidseg_cpp_test(test_min_cut)
rigidseg_cpp_test(test_graph_cut)
rigidseg_cpp_test(test_blend_weights)
rigidseg_cpp_test(test_window_merge)
rigidseg_cpp_test(test_knn)
rigidseg_cpp_test(test_transfer)
rigidseg_cpp_test(test_surface_fit)
rigidseg_cpp_test(test_motion_costs)

# The installed package works for a consumer: install into a scratch prefix, then
# configure and build tests/consumer against it with find_package(rigidseg).
add_test(NAME install_for_consumer
  COMMAND ${CMAKE_COMMAND} --install ${CMAKE_BINARY_DIR} --prefix ${CMAKE_BINARY_DIR}/consumer-prefix
          --component development)
add_test(NAME consumer_configure
  COMMAND ${CMAKE_COMMAND} -S ${PROJECT_SOURCE_DIR}/tests/consumer -B ${CMAKE_BINARY_DIR}/consumer-build
          -DCMAKE_PREFIX_PATH=${CMAKE_BINARY_DIR}/consumer-prefix -DCMAKE_BUILD_TYPE=Release)
add_test(NAME consumer_build COMMAND ${CMAKE_COMMAND} --build ${CMAKE_BINARY_DIR}/consumer-build)
add_test(NAME consumer_run COMMAND ${CMAKE_BINARY_DIR}/consumer-build/rigidseg_consumer)
set_tests_properties(consumer_configure PROPERTIES DEPENDS install_for_consumer)
set_tests_properties(consumer_build PROPERTIES DEPENDS consumer_configure)
set_tests_properties(consumer_run PROPERTIES DEPENDS consumer_build)
set_tests_properties(install_for_consumer consumer_configure consumer_build consumer_run PROPERTIES RUN_SERIAL TRUE)
