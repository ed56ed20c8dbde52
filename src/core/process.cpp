#include "core/process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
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

std::string signalName(int sig) {
  switch (sig) {
    case SIGSEGV: return "SIGSEGV";
    case SIGABRT: return "SIGABRT";
    case SIGBUS: return "SIGBUS";
    case SIGFPE: return "SIGFPE";
    case SIGILL: return "SIGILL";
    case SIGKILL: return "SIGKILL";
    case SIGTERM: return "SIGTERM";
    case SIGINT: return "SIGINT";
    case SIGPIPE: return "SIGPIPE";
    case SIGTRAP: return "SIGTRAP";
    default: return "signal " + std::to_string(sig);
  }
}

namespace {
// Reads what is there on fd (non-blocking) into out; false at end of file.
bool drain(int fd, std::string& out) {
  char buf[4096];
  for (;;) {
    const ssize_t n = read(fd, buf, sizeof buf);
    if (n > 0) {
      out.append(buf, static_cast<std::size_t>(n));
      continue;
    }
    if (n == 0) return false;
    return errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK;
  }
}
}  // namespace

// Stays whole: the spawn and the poll loop share the child's pid, its two pipes and the deadline.
WatchedResult runWatched(const std::vector<std::string>& argv, const WatchOptions& opt) {
  WatchedResult res;
  if (argv.empty()) {
    res.error = "runWatched: empty argument vector";
    return res;
  }
  int err[2], prog[2];
  if (pipe2(err, O_CLOEXEC | O_NONBLOCK) != 0) {
    res.error = std::string("pipe: ") + std::strerror(errno);
    return res;
  }
  if (pipe2(prog, O_CLOEXEC | O_NONBLOCK) != 0) {
    res.error = std::string("pipe: ") + std::strerror(errno);
    close(err[0]), close(err[1]);
    return res;
  }
  // The child's ends block: a child writing progress must not see EAGAIN.
  fcntl(err[1], F_SETFL, 0);
  fcntl(prog[1], F_SETFL, 0);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, err[1], STDERR_FILENO);
  posix_spawn_file_actions_adddup2(&fa, prog[1], 3);  // dup2 clears close-on-exec
  if (opt.quiet_stdout) posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP);
  posix_spawnattr_setpgroup(&attr, 0);  // a group of its own: a time limit kills all of it
  std::vector<std::string> env_store;
  for (char** e = environ; e && *e; ++e) env_store.emplace_back(*e);
  for (const auto& x : opt.extra_env) env_store.push_back(x);
  std::vector<char*> envp;
  for (auto& x : env_store) envp.push_back(x.data());
  envp.push_back(nullptr);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const int rc = posix_spawnp(&pid, args[0], &fa, &attr, args.data(), envp.data());
  posix_spawn_file_actions_destroy(&fa);
  posix_spawnattr_destroy(&attr);
  close(err[1]);
  close(prog[1]);
  if (rc != 0) {
    close(err[0]), close(prog[0]);
    res.error = "cannot run " + argv[0] + ": " + std::strerror(rc);
    return res;
  }
  res.pid = pid;
  std::string err_text, prog_text;
  bool err_open = true, prog_open = true, exited = false, term_sent = false;
  int status = 0;
  std::chrono::steady_clock::time_point term_at;
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  while (!exited || err_open || prog_open) {
    pollfd fds[2];
    int nfds = 0;
    if (err_open) fds[nfds++] = {err[0], POLLIN, 0};
    if (prog_open) fds[nfds++] = {prog[0], POLLIN, 0};
    if (nfds > 0) {
      if (poll(fds, static_cast<nfds_t>(nfds), 100) < 0 && errno != EINTR) break;
    } else {
      usleep(20000);
    }
    if (err_open) err_open = drain(err[0], err_text);
    if (prog_open) prog_open = drain(prog[0], prog_text);
    if (err_text.size() > 16384) err_text.erase(0, err_text.size() - 8192);
    if (prog_text.size() > 4096) prog_text.erase(0, prog_text.size() - 1024);
    if (!exited) {
      const pid_t w = waitpid(pid, &status, WNOHANG);
      if (w == pid) exited = true;
    }
    if (exited) {
      // Grandchildren holding the pipes open must not keep us here.
      if (err_open || prog_open) {
        drain(err[0], err_text), drain(prog[0], prog_text);
        err_open = prog_open = false;
      }
      continue;
    }
    if (opt.timeout_s > 0 && !res.timed_out && elapsed() > opt.timeout_s) {
      res.timed_out = true;
      kill(-pid, SIGKILL);
    }
    if (!term_sent && opt.stop_requested && opt.stop_requested()) {
      res.stopped = term_sent = true;
      term_at = std::chrono::steady_clock::now();
      kill(-pid, SIGTERM);
    }
    if (term_sent && std::chrono::steady_clock::now() - term_at > std::chrono::seconds(10)) kill(-pid, SIGKILL);
  }
  close(err[0]);
  close(prog[0]);
  if (!exited) {
    kill(-pid, SIGKILL);
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
  }
  res.wall_s = elapsed();
  if (WIFEXITED(status)) res.exit_code = WEXITSTATUS(status);
  if (WIFSIGNALED(status)) res.term_signal = WTERMSIG(status);
  res.stderr_tail = err_text.size() > 8192 ? err_text.substr(err_text.size() - 8192) : err_text;
  // The last complete line of the progress.
  const std::size_t end = prog_text.rfind('\n');
  if (end != std::string::npos) {
    const std::string upto = prog_text.substr(0, end);
    const std::size_t start = upto.rfind('\n');
    res.last_progress = start == std::string::npos ? upto : upto.substr(start + 1);
  }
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
