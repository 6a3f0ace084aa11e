cmake_minimum_required(VERSION 3.16)
project(estimator_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SteeringAngle.msg"
  "msg/WheelSpeeds.msg"
  "msg/VehicleState.msg"
  "msg/EstimatedParameter.msg"
  "msg/EstimatedParameters.msg"
  "msg/TyreLoads.msg"
  "msg/Innovation.msg"
  "msg/Innovations.msg"
  "srv/SetAdaptation.srv"
  DEPENDENCIES std_msgs
)

# ROS 2 from PyPI wheels: the wheels' exported Python-generator targets
# (e.g. std_msgs::std_msgs__rosidl_generator_py) name the Python and numpy include folders of the
# container the wheels were built in, which do not exist here, and CMake refuses non-existent
# include folders of imported targets. Point such entries at this machine's Python and numpy
# include folders. Entries that exist are kept as they are, so on a normal ROS 2 install
# (apt, source build) this changes nothing.
function(estimator_msgs_fix_imported_python_includes)
  get_property(_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  set(_fixed_any FALSE)
  set(_python_found FALSE)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_new_dirs "")
    set(_changed FALSE)
    foreach(_dir IN LISTS _dirs)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _new_dirs "${_dir}")
        continue()
      endif()
      if(NOT _python_found)
        find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
        set(_python_found TRUE)
      endif()
      if(_dir MATCHES "numpy")
        list(APPEND _new_dirs ${Python3_NumPy_INCLUDE_DIRS})
      elseif(_dir MATCHES "include/python[0-9]")
        list(APPEND _new_dirs ${Python3_INCLUDE_DIRS})
      else()
        message(WARNING "${_target}: include folder '${_dir}' does not exist; dropped")
      endif()
      set(_changed TRUE)
    endforeach()
    if(_changed)
      list(REMOVE_DUPLICATES _new_dirs)
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new_dirs}")
      set(_fixed_any TRUE)
    endif()
  endforeach()
  if(_fixed_any)
    message(STATUS "Rewrote non-existent Python/numpy include folders of imported targets "
      "(ROS 2 from PyPI wheels) to ${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endfunction()
estimator_msgs_fix_imported_python_includes()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
