// Fuzz target: a suite file (loadSuite: syntax, keys, sweeps, every method's parameters).
#include "core/errors.hpp"
#include "fuzz_common.hpp"
#include "harness/config/suite.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = mabdi::fuzz::writeInput("suite.json", data, size);
  try {
    (void)mabdi::loadSuite(path);
  } catch (const mabdi::Error&) {
  }
  return 0;
}
