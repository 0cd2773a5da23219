cmake_minimum_required(VERSION 3.16)
project(platoon_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/V2VBeacon.msg"
  "msg/Sensing.msg"
  "msg/PlatoonCommand.msg"
  "msg/PlatoonStatus.msg"
  "msg/WorldState.msg"
  "msg/FormationStep.msg"
  "msg/WorldEvent.msg"
  "msg/VehicleParams.msg"
  "msg/Signature.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

# Workaround for a defect of the PyPI ROS wheels: the exported CMake targets of the wheel-built
# message packages (std_msgs, builtin_interfaces, ...) carry the wheel build host's include dirs
# (/opt/python/cp311-cp311/include/python3.11 and .../numpy/_core/include), which do not exist
# here, so generation fails with "Imported target ... includes non-existent path". Point every
# imported target's INTERFACE_INCLUDE_DIRECTORIES that names such a path at the local Python and
# NumPy include dirs. A normal ROS install is unaffected (no such paths, nothing is rewritten).
if(NOT Python3_INCLUDE_DIRS OR NOT Python3_NumPy_INCLUDE_DIRS)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
endif()
get_property(_platoon_imported_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
set(_platoon_fixed_targets "")
foreach(_target IN LISTS _platoon_imported_targets)
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _dirs)
    continue()
  endif()
  set(_fixed "")
  set(_changed FALSE)
  foreach(_dir IN LISTS _dirs)
    if(_dir MATCHES "numpy/_core/include$" OR _dir MATCHES "numpy/core/include$")
      if(NOT EXISTS "${_dir}")
        set(_dir ${Python3_NumPy_INCLUDE_DIRS})
        set(_changed TRUE)
      endif()
    elseif(_dir MATCHES "/include/python3\\.[0-9]+$")
      if(NOT EXISTS "${_dir}")
        set(_dir ${Python3_INCLUDE_DIRS})
        set(_changed TRUE)
      endif()
    endif()
    list(APPEND _fixed ${_dir})
  endforeach()
  if(_changed)
    list(REMOVE_DUPLICATES _fixed)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
    list(APPEND _platoon_fixed_targets ${_target})
  endif()
endforeach()
list(LENGTH _platoon_fixed_targets _platoon_fixed_count)
message(STATUS "platoon_msgs: fixed the Python/NumPy include dirs of ${_platoon_fixed_count} imported targets")

ament_export_dependencies(rosidl_default_runtime)
ament_package()
