#pragma once
// Ctrl-C: the first SIGINT (or SIGTERM) only raises a flag, which the harness reads between
// frames, so that it finishes the current frame, writes what is finished and marks the rest
// "interrupted"; a second one ends the process at once (the files already written stay whole:
// they are renamed into place).
namespace mabdi {

/// Installs the handler (idempotent).
void installInterruptHandler();
/// Whether a SIGINT or SIGTERM has arrived since the handler was installed.
bool interruptRequested();
/// The signal that interrupted (0: none).
int interruptSignal();

}  // namespace mabdi
