#pragma once
// The subcommands whose work is more than parsing: each in a file of its own (src/app/).
#include <cstdint>
#include <string>

namespace mabdi {

/// `mabdi-bench simulate`: a simulated sequence written in the TUM RGB-D layout (simulate.cpp).
int simulate(const std::string& scene_name, int frames, const std::string& noise, std::uint64_t seed, const std::string& pose_error,
             bool pose_walk, double clock_offset_ms, const std::string& out);
/// `mabdi-bench calibrate`: a recording's own sensor, as text or one JSON object (calibrate.cpp).
int printCalibration(const std::string& dataset, const std::string& camera, bool as_json, bool no_cache);

}  // namespace mabdi
