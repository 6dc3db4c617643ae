# Builds the ACLFiber FMUs (FMI 2.0 and FMI 3.0 co-simulation) for one specimen,
# and the ACLKnee FMUs (the knee model the ligament is coupled to).
#
#   cmake -S buildscripts -B build -DSPECIMEN=<abs specimen folder> \
#         -DPython3_EXECUTABLE=<python with fmpy and the aclfiber package>
#   cmake --build build                  # core libraries, the FMU binaries, C tests
#   cmake --build build --target fmus    # dist/ACLFiber_fmi2.fmu, dist/ACLFiber_fmi3.fmu,
#                                        # the FMI cross-check tree dist/cross-check,
#                                        # dist/ACLKnee_fmi2.fmu, dist/ACLKnee_fmi3.fmu and
#                                        # the SSP of the two coupled, dist/ACLDrawer.ssp
#
# Both FMUs share the FMI layer (fmu_src/fmi: FMI_LAYER_SOURCES, fmi2/3Functions.c);
# each links its adapter (acl_adapter.c, knee_adapter.c) and its core.
# generate.py writes the model descriptions, the build description, the C
# header acl_variables.h and the documentation from variables.py and the
# specimen into build/generated (at configure time, and again at build time
# when one of its inputs changed).  The number of fibers is fixed per build.
cmake_minimum_required(VERSION 3.16)
project(ACLFiber LANGUAGES C)

get_filename_component(ACL_REPO "${CMAKE_CURRENT_SOURCE_DIR}/.." ABSOLUTE)
set(SPECIMEN "${ACL_REPO}/data/specimens/human_lenhart2015" CACHE PATH
    "Specimen folder (with specimen.txt) embedded in the FMUs")
set(FMU_OUTPUT_DIR "${ACL_REPO}/dist" CACHE PATH "Folder the fmus target writes the FMUs to")
option(ACL_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(ACL_REFERENCE "Simulate each FMU over its reference experiment, pack the results into it \
and write the FMI cross-check tree FMU_OUTPUT_DIR/cross-check" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(Python3 REQUIRED COMPONENTS Interpreter)

# The FMI headers come with fmpy (its c-code folder); they are not copied.
execute_process(
    COMMAND "${Python3_EXECUTABLE}" -c
            "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'), end='')"
    OUTPUT_VARIABLE FMI_HEADERS RESULT_VARIABLE rc ERROR_VARIABLE err)
if(rc OR NOT EXISTS "${FMI_HEADERS}/fmi2Functions.h" OR NOT EXISTS "${FMI_HEADERS}/fmi3Functions.h")
    message(FATAL_ERROR "Cannot find the FMI headers of fmpy with ${Python3_EXECUTABLE}: ${err}")
endif()

if(IS_DIRECTORY "${SPECIMEN}")
    set(SPECIMEN_FILE "${SPECIMEN}/specimen.txt")
else()
    set(SPECIMEN_FILE "${SPECIMEN}")
endif()
if(NOT EXISTS "${SPECIMEN_FILE}")
    message(FATAL_ERROR "Specimen file not found: ${SPECIMEN_FILE} (set -DSPECIMEN=<folder>)")
endif()

# ---------------------------------------------------------------------------
# Compiler settings

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(MSVC)
    add_compile_options(/W4 /WX)
else()
    add_compile_options(-Wall -Wextra -Wpedantic -Werror)
endif()
if(ACL_SANITIZE)
    # -O1: the sanitizers' recommended level (ASan's checks stay, the solvers
    # run several times faster than at the Debug build's -O0)
    add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer
                        -fno-sanitize-recover=undefined -O1)
    add_link_options(-fsanitize=address,undefined)
endif()

# ---------------------------------------------------------------------------
# Generated files

set(CORE_DIR "${ACL_REPO}/fmu_src/core")
set(FMI_DIR "${ACL_REPO}/fmu_src/fmi")
set(GEN_DIR "${CMAKE_BINARY_DIR}/generated")
# The FMI layer of both FMUs, without the API of one FMI version and the adapter.
set(FMI_LAYER_SOURCES "${FMI_DIR}/fmu_instance.c" "${FMI_DIR}/fmu_log.c" "${FMI_DIR}/fmu_resources.c"
    "${FMI_DIR}/fmu_state.c" "${FMI_DIR}/fmu_variables.c")
file(GLOB CORE_SOURCES CONFIGURE_DEPENDS "${CORE_DIR}/*.c")
if(NOT CORE_SOURCES)
    message(FATAL_ERROR "No core sources in ${CORE_DIR}")
endif()

# Sources common to both FMUs, by name, for the SourceFiles / buildDescription.
set(COMMON_SOURCE_NAMES "")
foreach(f IN LISTS CORE_SOURCES FMI_LAYER_SOURCES ITEMS "${FMI_DIR}/acl_adapter.c")
    get_filename_component(name "${f}" NAME)
    list(APPEND COMMON_SOURCE_NAMES "${name}")
endforeach()

set(GENERATE_COMMAND "${Python3_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/generate.py"
    --specimen "${SPECIMEN}" --out "${GEN_DIR}" --sources ${COMMON_SOURCE_NAMES})
set(GENERATED_FILES
    "${GEN_DIR}/acl_variables.h"
    "${GEN_DIR}/fmi2/modelDescription.xml"
    "${GEN_DIR}/fmi3/modelDescription.xml"
    "${GEN_DIR}/fmi3/buildDescription.xml"
    "${GEN_DIR}/documentation/index.html"
    "${GEN_DIR}/specimen.txt")

# At configure time, so that a bad specimen fails early ...
execute_process(COMMAND ${GENERATE_COMMAND} RESULT_VARIABLE rc)
if(rc)
    message(FATAL_ERROR "generate.py failed for the specimen ${SPECIMEN}")
endif()
# The Python specimen parser generate.py uses: the clone's, or, for the
# copy of the sources an installed package carries (aclfiber/source,
# python/setup.py), that package's.
if(EXISTS "${ACL_REPO}/python/aclfiber/specimen.py")
    set(SPECIMEN_PARSER "${ACL_REPO}/python/aclfiber/specimen.py")
else()
    get_filename_component(SPECIMEN_PARSER "${ACL_REPO}/../specimen.py" ABSOLUTE)
endif()
# ... and at build time when the table, the generator or the specimen changed.
# generate.py rewrites only files whose content changed, hence the stamp.
add_custom_command(
    OUTPUT "${GEN_DIR}/generate.stamp"
    BYPRODUCTS ${GENERATED_FILES}
    COMMAND ${GENERATE_COMMAND}
    COMMAND "${CMAKE_COMMAND}" -E touch "${GEN_DIR}/generate.stamp"
    DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/generate.py" "${CMAKE_CURRENT_SOURCE_DIR}/variables.py"
            "${CORE_DIR}/acl_parameters.h" "${SPECIMEN_FILE}" "${SPECIMEN_PARSER}"
    COMMENT "Generating model descriptions and acl_variables.h for ${SPECIMEN}"
    VERBATIM)
add_custom_target(acl_generated DEPENDS "${GEN_DIR}/generate.stamp")

# ---------------------------------------------------------------------------
# The core, as a static library (also linked by the C tests)

add_library(aclcore STATIC ${CORE_SOURCES})
target_include_directories(aclcore PUBLIC "${CORE_DIR}" "${GEN_DIR}")
set_target_properties(aclcore PROPERTIES POSITION_INDEPENDENT_CODE ON C_VISIBILITY_PRESET hidden)
if(UNIX)
    target_link_libraries(aclcore PUBLIC m)
endif()
add_dependencies(aclcore acl_generated)

# The knee: its core (with the state codec and the rotations of the
# ligament's core) and its generated files in build/knee/generated.
set(KNEE_DIR "${ACL_REPO}/fmu_src/knee")
set(KNEE_GEN_DIR "${CMAKE_BINARY_DIR}/knee/generated")
file(GLOB KNEE_SOURCES CONFIGURE_DEPENDS "${KNEE_DIR}/*.c")
set(KNEE_SOURCE_NAMES "")
set(KNEE_SHARED_CORE_SOURCES "${CORE_DIR}/state.c" "${CORE_DIR}/pose.c" "${CORE_DIR}/number_text.c")
foreach(f IN LISTS KNEE_SOURCES KNEE_SHARED_CORE_SOURCES FMI_LAYER_SOURCES ITEMS
        "${FMI_DIR}/knee_adapter.c")
    get_filename_component(name "${f}" NAME)
    list(APPEND KNEE_SOURCE_NAMES "${name}")
endforeach()
set(KNEE_GENERATE_COMMAND "${Python3_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/generate.py"
    --model knee --out "${KNEE_GEN_DIR}" --sources ${KNEE_SOURCE_NAMES})
execute_process(COMMAND ${KNEE_GENERATE_COMMAND} RESULT_VARIABLE rc)
if(rc)
    message(FATAL_ERROR "generate.py failed for the knee")
endif()
add_custom_command(
    OUTPUT "${KNEE_GEN_DIR}/generate.stamp"
    COMMAND ${KNEE_GENERATE_COMMAND}
    COMMAND "${CMAKE_COMMAND}" -E touch "${KNEE_GEN_DIR}/generate.stamp"
    DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/generate.py" "${CMAKE_CURRENT_SOURCE_DIR}/variables.py"
            "${CORE_DIR}/acl_parameters.h" "${CMAKE_CURRENT_SOURCE_DIR}/knee_variables.py" "${KNEE_DIR}/knee_ligaments.c"
            "${KNEE_DIR}/knee_model.h"
    COMMENT "Generating the knee's model descriptions and knee_variables.h"
    VERBATIM)
add_custom_target(knee_generated DEPENDS "${KNEE_GEN_DIR}/generate.stamp")

add_library(kneecore STATIC ${KNEE_SOURCES} ${KNEE_SHARED_CORE_SOURCES})
target_include_directories(kneecore PUBLIC "${KNEE_DIR}" "${CORE_DIR}")
set_target_properties(kneecore PROPERTIES POSITION_INDEPENDENT_CODE ON C_VISIBILITY_PRESET hidden)
if(UNIX)
    target_link_libraries(kneecore PUBLIC m)
endif()

# ---------------------------------------------------------------------------
# The FMU binaries: model identifier ACLFiber for both FMI versions, so they
# are built into separate folders.

if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
    set(ARCH x86_64)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64|ARM64)$")
    set(ARCH aarch64)
else()
    set(ARCH "${CMAKE_SYSTEM_PROCESSOR}")
endif()
if(WIN32)
    set(PLATFORM2 win64)
    set(PLATFORM3 "${ARCH}-windows")
elseif(APPLE)
    set(PLATFORM2 darwin64)
    set(PLATFORM3 "${ARCH}-darwin")
else()
    set(PLATFORM2 linux64)
    set(PLATFORM3 "${ARCH}-linux")
endif()

# One FMU binary: the shared FMI layer, the model's adapter, its core
# library and generated header folder, into <binaryDir>/binaries/<platform>.
function(add_fmu target identifier version adapter core generated binaryDir generatedTarget)
    add_library(${target} SHARED ${FMI_LAYER_SOURCES} "${FMI_DIR}/${adapter}"
                "${FMI_DIR}/fmi${version}Functions.c")
    target_include_directories(${target} PRIVATE "${FMI_HEADERS}" "${FMI_DIR}" "${generated}")
    target_link_libraries(${target} PRIVATE ${core})
    set_target_properties(${target} PROPERTIES
        OUTPUT_NAME ${identifier} PREFIX ""
        C_VISIBILITY_PRESET hidden
        LIBRARY_OUTPUT_DIRECTORY "${binaryDir}/binaries/${PLATFORM${version}}"
        RUNTIME_OUTPUT_DIRECTORY "${binaryDir}/binaries/${PLATFORM${version}}")
    if(CMAKE_SYSTEM_NAME STREQUAL "Linux" AND NOT ACL_SANITIZE)
        target_link_options(${target} PRIVATE "LINKER:--no-undefined")
    endif()
    add_dependencies(${target} ${generatedTarget})
endfunction()

foreach(v 2 3)
    add_fmu(ACLFiber_fmi${v} ACLFiber ${v} acl_adapter.c aclcore "${GEN_DIR}"
            "${CMAKE_BINARY_DIR}/fmi${v}" acl_generated)
    add_fmu(ACLKnee_fmi${v} ACLKnee ${v} knee_adapter.c kneecore "${KNEE_GEN_DIR}"
            "${CMAKE_BINARY_DIR}/knee/fmi${v}" knee_generated)
endforeach()

# ---------------------------------------------------------------------------
# Packaging: dist/ACLFiber_fmi2.fmu and dist/ACLFiber_fmi3.fmu, and (ACL_REFERENCE)
# dist/cross-check.  package_fmu.py packs each FMU, simulates it over the
# reference experiment (cross_check.py; cached in build/reference by the FMU's
# bytes, so an unchanged build does not simulate) and packs it again with the
# results.  It rewrites only files whose bytes changed.

if(ACL_REFERENCE)
    set(REFERENCE_ARGS --reference-cache "${CMAKE_BINARY_DIR}/reference")
else()
    set(REFERENCE_ARGS --no-reference)
endif()
# The reference simulation loads the FMU into Python: a sanitizer build needs
# the sanitizer runtimes preloaded (as the Makefile does for pytest).
set(PACKAGE_LAUNCHER "")
if(ACL_SANITIZE AND ACL_REFERENCE AND CMAKE_C_COMPILER_ID STREQUAL "GNU")
    execute_process(COMMAND "${CMAKE_C_COMPILER}" -print-file-name=libasan.so
                    OUTPUT_VARIABLE ASAN_LIB OUTPUT_STRIP_TRAILING_WHITESPACE)
    execute_process(COMMAND "${CMAKE_C_COMPILER}" -print-file-name=libubsan.so
                    OUTPUT_VARIABLE UBSAN_LIB OUTPUT_STRIP_TRAILING_WHITESPACE)
    set(PACKAGE_LAUNCHER "${CMAKE_COMMAND}" -E env "LD_PRELOAD=${ASAN_LIB}:${UBSAN_LIB}"
                         "ASAN_OPTIONS=detect_leaks=0")
endif()

add_custom_target(fmus
    COMMAND ${PACKAGE_LAUNCHER} "${Python3_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/package_fmu.py"
            --generated "${GEN_DIR}" --sources "${CORE_DIR}" "${FMI_DIR}"
            --out "${FMU_OUTPUT_DIR}"
            --binary2 "$<TARGET_FILE:ACLFiber_fmi2>" --platform2 "${PLATFORM2}"
            --binary3 "$<TARGET_FILE:ACLFiber_fmi3>" --platform3 "${PLATFORM3}"
            ${REFERENCE_ARGS}
    COMMENT "Packaging the FMUs into ${FMU_OUTPUT_DIR}"
    VERBATIM)
add_dependencies(fmus ACLFiber_fmi2 ACLFiber_fmi3 acl_generated)

# The knee FMUs: no reference experiment, and the ligament's cross-check tree
# is left alone.
add_custom_target(knee_fmus
    COMMAND "${Python3_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/package_fmu.py"
            --model-identifier ACLKnee
            --generated "${KNEE_GEN_DIR}" --sources "${KNEE_DIR}" "${CORE_DIR}" "${FMI_DIR}"
            --out "${FMU_OUTPUT_DIR}"
            --binary2 "$<TARGET_FILE:ACLKnee_fmi2>" --platform2 "${PLATFORM2}"
            --binary3 "$<TARGET_FILE:ACLKnee_fmi3>" --platform3 "${PLATFORM3}"
            --no-reference --no-cross-check
    COMMENT "Packaging the knee FMUs into ${FMU_OUTPUT_DIR}"
    VERBATIM)
add_dependencies(knee_fmus ACLKnee_fmi2 ACLKnee_fmi3 knee_generated)
add_dependencies(fmus knee_fmus)

# The coupled drawer test as an SSP file (python/aclfiber/ssp.py): both FMI 2
# FMUs, connected.
add_custom_command(TARGET fmus POST_BUILD
    COMMAND "${Python3_EXECUTABLE}" -m aclfiber.ssp --acl "${FMU_OUTPUT_DIR}/ACLFiber_fmi2.fmu"
            --knee "${FMU_OUTPUT_DIR}/ACLKnee_fmi2.fmu" --out "${FMU_OUTPUT_DIR}/ACLDrawer.ssp"
    COMMENT "Writing ${FMU_OUTPUT_DIR}/ACLDrawer.ssp"
    VERBATIM)

# ---------------------------------------------------------------------------
# Tests (C unit tests of the core, written in tests/c)

enable_testing()
if(EXISTS "${ACL_REPO}/tests/c/CMakeLists.txt")
    add_subdirectory("${ACL_REPO}/tests/c" "${CMAKE_BINARY_DIR}/tests_c")
endif()
