#include "core/interrupt.hpp"

#include <unistd.h>

#include <csignal>

namespace mabdi {
namespace {
volatile std::sig_atomic_t g_signal = 0;

extern "C" void onInterrupt(int sig) {
  if (g_signal != 0) _exit(128 + sig);  // the second one: at once
  g_signal = sig;
}
}  // namespace

void installInterruptHandler() {
  struct sigaction sa {};
  sa.sa_handler = onInterrupt;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = 0;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

bool interruptRequested() { return g_signal != 0; }
int interruptSignal() { return static_cast<int>(g_signal); }

}  // namespace mabdi
