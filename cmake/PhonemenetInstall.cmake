# Installs the libraries, headers, data files and an exported CMake package so that a
# downstream project can `find_package(phonemenet)` and link phonemenet::phonemenet.
include(CMakePackageConfigHelpers)

set(_pn_targets phonemenet phonemenet_datasets phonemenet_pipeline phonemenet_evaluation phonemenet_view phonemenet_cli
                phonemenet_exe)
install(TARGETS ${_pn_targets} EXPORT phonemenetTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
foreach(dir phonemenet datasets evaluation)
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/${dir}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/${dir}
          FILES_MATCHING PATTERN "*.h" PATTERN "*_internal.h" EXCLUDE)  # *_internal.h: shared by a room's files only
endforeach()
install(FILES ${PROJECT_BINARY_DIR}/generated/phonemenet/core/version_stamp.h
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/phonemenet/core)
# Data files the library reads at run time (symbol tables, viseme tables, ...).
install(DIRECTORY ${PROJECT_SOURCE_DIR}/phonemenet/ DESTINATION ${CMAKE_INSTALL_DATADIR}/phonemenet
        FILES_MATCHING PATTERN "*.txt" PATTERN "*.tsv" PATTERN "*.yaml" PATTERN "CMakeLists.txt" EXCLUDE)

set(_pn_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/phonemenet)
install(EXPORT phonemenetTargets NAMESPACE phonemenet:: DESTINATION ${_pn_cmake_dir})
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/phonemenetConfig.cmake.in
                              ${PROJECT_BINARY_DIR}/phonemenetConfig.cmake
                              INSTALL_DESTINATION ${_pn_cmake_dir})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/phonemenetConfigVersion.cmake
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/phonemenetConfig.cmake ${PROJECT_BINARY_DIR}/phonemenetConfigVersion.cmake
              ${PROJECT_SOURCE_DIR}/cmake/PhonemenetDependencies.cmake ${PROJECT_SOURCE_DIR}/cmake/FindFlite.cmake
        DESTINATION ${_pn_cmake_dir})
