// Bus epochs: which incarnation of a bus a mirrored record comes from, so that a receiver notices when the
// sender's bus was recreated (its supervisor restarted: stream numbers start again at 1) instead of dropping
// every new record as a duplicate of one it already holds.
//
// bus_epoch(): a 64-bit identity of one bus segment, derived from its header (creation times, creator pid and
// start time): the same for every process attached to that segment, different for a recreated one. The
// sender puts it in its HELLO (handshake.hpp).
//
// The receiver maps the sender's numbers into its own: local = remote + base. The base is 0 until the sender's
// epoch changes; then it becomes the local head, so the new bus's record 1 is the next local record and local
// numbers keep growing, as every reader of the channel expects (a stream reader's position, "lost" counts).
// EpochStore keeps (sender epoch, base) per received channel in a small file next to the receiver's bus
// (/dev/shm/ballu-sync.<ns>.<name>.epochs), so a restarted receiver daemon still maps the numbers right; the
// file is bound to the receiver's own bus epoch, so a recreated receiving bus starts afresh (base 0); the files
// of buses that are gone are removed by the next daemon that opens a store (remove_orphans()).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>

#include "ballu/bus/bus.hpp"

namespace ballu::sync {

// The identity of the segment `bus` is attached to (never 0).
uint64_t bus_epoch(const bus::Bus& bus);

class EpochStore {
 public:
  struct Entry {
    uint64_t peer_epoch = 0;  // the sender's bus_epoch() these numbers come from
    uint64_t base = 0;        // local = remote + base
    bool operator==(const Entry&) const = default;
  };

  EpochStore() = default;  // in memory only
  // Loads `path` (a missing, unreadable or malformed file, or one of another own epoch, is an empty store:
  // it only holds what can be recomputed at the price of one base of 0).
  EpochStore(std::string path, uint64_t own_epoch);

  std::optional<Entry> get(const std::string& channel) const;
  // Records an entry and rewrites the file (write to a temporary, rename). "" or why it could not be saved
  // (the entry is kept in memory either way).
  std::string put(const std::string& channel, Entry entry);

  // /dev/shm/ballu-sync.<ns>.<name>.epochs
  static std::string default_path(const std::string& ns, const std::string& name);
  // Removes the /dev/shm/ballu-sync.<ns>.*.epochs files whose bus /dev/shm/ballu.<ns> no longer exists.
  static void remove_orphans();

 private:
  std::string path_;
  uint64_t own_ = 0;
  std::map<std::string, Entry> entries_;
};

}  // namespace ballu::sync
