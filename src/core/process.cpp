#include "core/process.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>

extern char** environ;

namespace mabdi {

ProcessResult runProcess(const std::vector<std::string>& argv, bool quiet_stdout, const std::string& stdout_file) {
  ProcessResult res;
  if (argv.empty()) {
    res.error = "runProcess: empty argument vector";
    return res;
  }
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) {
    res.error = std::string("pipe: ") + std::strerror(errno);
    return res;
  }
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, fds[1], STDERR_FILENO);
  posix_spawn_file_actions_addclose(&fa, fds[0]);
  posix_spawn_file_actions_addclose(&fa, fds[1]);
  if (!stdout_file.empty())
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, stdout_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  else if (quiet_stdout)
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  close(fds[1]);
  if (rc != 0) {
    close(fds[0]);
    res.error = "cannot run " + argv[0] + ": " + std::strerror(rc);
    return res;
  }
  char buf[4096];
  for (;;) {
    const ssize_t n = read(fds[0], buf, sizeof buf);
    if (n > 0) {
      res.stderr_text.append(buf, static_cast<std::size_t>(n));
    } else if (n == 0 || errno != EINTR) {
      break;
    }
  }
  close(fds[0]);
  int status = 0;
  pid_t w;
  while ((w = waitpid(pid, &status, 0)) < 0 && errno == EINTR) {
  }
  if (w < 0) {
    res.error = std::string("waitpid: ") + std::strerror(errno);
    return res;
  }
  if (WIFEXITED(status))
    res.exit_code = WEXITSTATUS(status);
  else if (WIFSIGNALED(status))
    res.exit_code = 128 + WTERMSIG(status);
  return res;
}

namespace {
const std::string kHugeTunable = "glibc.malloc.hugetlb";

// Whether the tunables (GLIBC_TUNABLES: name=value items between ':') name glibc.malloc.hugetlb,
// and the value they give it.
bool findHugeTunable(const std::string& tunables, std::string* value) {
  std::size_t start = 0;
  while (start <= tunables.size()) {
    const std::size_t end = std::min(tunables.find(':', start), tunables.size());
    const std::string item = tunables.substr(start, end - start);
    if (item.compare(0, kHugeTunable.size(), kHugeTunable) == 0 &&
        (item.size() == kHugeTunable.size() || item[kHugeTunable.size()] == '=')) {
      if (value) *value = item.size() > kHugeTunable.size() ? item.substr(kHugeTunable.size() + 1) : "";
      return true;
    }
    start = end + 1;
  }
  return false;
}
}  // namespace

std::string detail::withHugePageTunable(const std::string& tunables) {
  if (findHugeTunable(tunables, nullptr)) return "";  // set by the user: theirs stands
  return (tunables.empty() ? "" : tunables + ":") + kHugeTunable + "=1";
}

void reexecWithHugePageMalloc(char** argv) {
  if (const char* off = std::getenv("MABDI_HUGE_PAGES"); off && std::string(off) == "0") return;
  const char* env = std::getenv("GLIBC_TUNABLES");
  const bool had = env != nullptr;
  const std::string current = had ? env : "";
  const std::string tunables = detail::withHugePageTunable(current);
  if (tunables.empty()) return;
  if (setenv("GLIBC_TUNABLES", tunables.c_str(), 1) != 0) return;
  execv("/proc/self/exe", argv);
  // The exec failed: go on without, and leave the environment as it was for the children.
  if (had)
    setenv("GLIBC_TUNABLES", current.c_str(), 1);
  else
    unsetenv("GLIBC_TUNABLES");
}

std::string hugePageMallocState() {
  const char* t = std::getenv("GLIBC_TUNABLES");
  std::string v;
  return findHugeTunable(t ? t : "", &v) && (v == "1" || v == "2") ? "on" : "off";
}

}  // namespace mabdi
