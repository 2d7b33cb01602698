# export/ sources, relative to phonemenet/train/.
#   arkit_solve  deltas -> ARKit weights (bounded least squares)
#   gltf         .glb writer (the reader is a codec: formats/glb.h)
#   image        PNG (zlib), bitmap font, compositing (no LibTorch)
#   render       OSMesa (dlopen'ed at run time) + ffmpeg pipe
#   exporters    the export directory: npy/obj/ply/csv/wav/glb/mp4; render inputs
list(APPEND PHONEMENET_PIPELINE_SOURCES ../export/arkit_solve.cpp ../export/gltf.cpp ../export/image.cpp
     ../export/render.cpp ../export/exporters.cpp)

# OSMesa headers (Debian libosmesa6-dev) are needed at build time only: the library is dlopen'ed when a
# render starts, so a machine without it gets one error naming the package instead of a loader failure.
find_package(PkgConfig REQUIRED)
pkg_check_modules(PHONEMENET_OSMESA QUIET osmesa)
if(PHONEMENET_OSMESA_FOUND)
  set_source_files_properties(../export/render.cpp PROPERTIES COMPILE_DEFINITIONS PHONEMENET_HAVE_OSMESA=1
                              INCLUDE_DIRECTORIES "${PHONEMENET_OSMESA_INCLUDE_DIRS}" SKIP_UNITY_BUILD_INCLUSION ON)
else()
  message(STATUS "phonemenet: OSMesa (pkg-config osmesa) not found; `phonemenet render` will report it "
                 "(apt-get install -y libosmesa6-dev)")
endif()
# zlib (PNG) and dlopen: linked once the phonemenet_pipeline target exists (it is created after this file).
cmake_language(DEFER CALL target_link_libraries phonemenet_pipeline PRIVATE ZLIB::ZLIB ${CMAKE_DL_LIBS})
