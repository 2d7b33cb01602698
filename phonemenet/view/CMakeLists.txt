# `phonemenet view`: the session and the local web server (library phonemenet_view), and the page,
# bundled at build time from the npm registry (three.js; pinned in web/package-lock.json) into
# <build>/share/phonemenet/viewer, where the executable finds it (../share/phonemenet/viewer).
# cpp-httplib: PkgConfig::PHONEMENET_HTTPLIB (cmake/PhonemenetDependencies.cmake).
add_library(phonemenet_view STATIC session.cpp server.cpp)
target_link_libraries(phonemenet_view PUBLIC phonemenet PRIVATE PkgConfig::PHONEMENET_HTTPLIB pthread)
phonemenet_warnings(phonemenet_view)

option(PHONEMENET_VIEWER "Bundle the viewer page with node and npm (needs the npm registry at build time)" ON)
find_program(PHONEMENET_NODE node)
find_program(PHONEMENET_NPM npm)
set(PHONEMENET_VIEWER_OUT ${PROJECT_BINARY_DIR}/share/phonemenet/viewer)
set(PHONEMENET_VIEWER_NPM ${PROJECT_BINARY_DIR}/viewer_npm)
set(_web ${CMAKE_CURRENT_SOURCE_DIR}/web)
if(PHONEMENET_VIEWER AND PHONEMENET_NODE AND PHONEMENET_NPM)
  # npm ci: exactly the locked versions, into the build tree (the source tree stays clean).
  add_custom_command(
    OUTPUT ${PHONEMENET_VIEWER_NPM}/node_modules/.package-lock.json
    COMMAND ${CMAKE_COMMAND} -E make_directory ${PHONEMENET_VIEWER_NPM}
    COMMAND ${CMAKE_COMMAND} -E copy ${_web}/package.json ${_web}/package-lock.json ${PHONEMENET_VIEWER_NPM}
    COMMAND ${PHONEMENET_NPM} ci --no-audit --no-fund --loglevel=error
    WORKING_DIRECTORY ${PHONEMENET_VIEWER_NPM}
    DEPENDS ${_web}/package.json ${_web}/package-lock.json
    COMMENT "viewer: npm ci (three.js, esbuild, puppeteer-core for the browser tests)"
    VERBATIM)
  add_custom_command(
    OUTPUT ${PHONEMENET_VIEWER_OUT}/viewer.js ${PHONEMENET_VIEWER_OUT}/index.html
    COMMAND ${PHONEMENET_NODE} ${_web}/build.mjs ${PHONEMENET_VIEWER_OUT} ${PHONEMENET_VIEWER_NPM}/node_modules
    DEPENDS ${_web}/build.mjs ${_web}/src/viewer.js ${_web}/index.html ${_web}/viewer.css
            ${PHONEMENET_VIEWER_NPM}/node_modules/.package-lock.json
    COMMENT "viewer: bundling the page"
    VERBATIM)
  add_custom_target(phonemenet_viewer ALL DEPENDS ${PHONEMENET_VIEWER_OUT}/viewer.js)
  install(DIRECTORY ${PHONEMENET_VIEWER_OUT}/ DESTINATION ${CMAKE_INSTALL_DATADIR}/phonemenet/viewer)
  set(PHONEMENET_VIEWER_BUILT ON CACHE INTERNAL "")
else()
  message(STATUS "PhonemeNet: the viewer page is not bundled (PHONEMENET_VIEWER=${PHONEMENET_VIEWER}, "
                 "node: ${PHONEMENET_NODE}, npm: ${PHONEMENET_NPM}); `phonemenet view` will say so")
  set(PHONEMENET_VIEWER_BUILT OFF CACHE INTERNAL "")
endif()
