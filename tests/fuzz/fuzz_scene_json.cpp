// Fuzz target: a scene file (readJsonFile, parseScene; its mesh files are read too).
#include "core/errors.hpp"
#include "core/json_util.hpp"
#include "fuzz_common.hpp"
#include "scene/scene.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = mabdi::fuzz::writeInput("scene.json", data, size);
  try {
    const mabdi::SceneSpec s = mabdi::parseScene(mabdi::readJsonFile(path), path);
    (void)s.poses(3);
  } catch (const mabdi::Error&) {
  }
  return 0;
}
