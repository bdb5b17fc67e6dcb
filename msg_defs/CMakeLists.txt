cmake_minimum_required(VERSION 3.20)
project(light3dpose_msgs NONE)
enable_language(C CXX)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

# The .msg files sit beside this file (light3dpose's bag tools read them from there too);
# rosidl wants them under msg/, so they are copied there and named as <base>:msg/<file> tuples.
set(_msgs Skeleton3D.msg Skeleton3DArray.msg)
set(_tuples "")
foreach(_msg IN LISTS _msgs)
  configure_file(${_msg} ${CMAKE_CURRENT_BINARY_DIR}/msg/${_msg} COPYONLY)
  list(APPEND _tuples "${CMAKE_CURRENT_BINARY_DIR}:msg/${_msg}")
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_tuples}
  DEPENDENCIES geometry_msgs std_msgs
)

# PyPI's ROS wheels (pip install ros-jazzy-*) carry the Python and numpy include directories of
# the machine that built them in their exported targets; CMake's generate step stops on such a
# missing path. Where one is missing, this Python's own directory takes its place (no effect on
# a regular ROS install, where the paths exist).
include(cmake/wheel_include_dirs.cmake)
cmake_language(DEFER DIRECTORY ${CMAKE_SOURCE_DIR} CALL light3dpose_fix_wheel_include_dirs)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
