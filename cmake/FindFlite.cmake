# FindFlite: flite ships no CMake config. Defines the imported target Flite::Flite
# (core + US English language, CMU lexicon and the voices Debian ships: kal, kal16, awb, rms, slt).
find_path(Flite_INCLUDE_DIR NAMES flite/flite.h)
set(_flite_parts flite_cmu_us_kal flite_cmu_us_kal16 flite_cmu_us_awb flite_cmu_us_rms flite_cmu_us_slt
    flite_usenglish flite_cmulex flite)
set(Flite_LIBRARIES "")
foreach(_part IN LISTS _flite_parts)
  find_library(Flite_${_part}_LIBRARY NAMES ${_part})
  list(APPEND Flite_LIBRARIES "${Flite_${_part}_LIBRARY}")
  list(APPEND _flite_vars Flite_${_part}_LIBRARY)
endforeach()
include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(Flite REQUIRED_VARS Flite_INCLUDE_DIR ${_flite_vars})
if(Flite_FOUND AND NOT TARGET Flite::Flite)
  add_library(Flite::Flite INTERFACE IMPORTED GLOBAL)
  set_target_properties(Flite::Flite PROPERTIES
    INTERFACE_INCLUDE_DIRECTORIES "${Flite_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${Flite_LIBRARIES};m")
endif()
