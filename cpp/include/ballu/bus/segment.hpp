// The POSIX shared-memory segment of one robot namespace: /dev/shm/ballu.<namespace>.
//
// create() lays a Table out in a new segment: it reserves the memory (posix_fallocate, so a full /dev/shm is
// an error now rather than a SIGBUS later), writes header, directory and schema text, and publishes the magic
// last. A failure on the way unlinks the half-made segment: no corrupt segment is ever left behind.
// attach() checks magic, version, sizes and the schema hash, and rebuilds the Table from the schema text in
// the segment itself, so a tool can attach without the YAML file.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "ballu/bus/channel_control.hpp"
#include "ballu/bus/layout.hpp"

namespace ballu::bus {

inline constexpr mode_t kDefaultSegmentMode = 0660;  // owner and group: nodes may run as different users

// What is known about an existing segment without fully attaching to it (for create() and `bus inspect`).
struct SegmentProbe {
  bool exists = false;
  bool complete = false;  // the magic is published
  int32_t creator_pid = 0;
  bool creator_alive = false;
  uint64_t size = 0;
  uint32_t owner_uid = 0;
  uint32_t mode = 0;
};

class Segment {
 public:
  static std::string shm_name(const std::string& ns);  // "/ballu.<ns>" (validates ns)
  static std::string path(const std::string& ns);      // "/dev/shm/ballu.<ns>"

  // Throws kSegmentExists if a segment of that name exists, unless it is stale (its creator is dead or it is
  // incomplete) and replace_stale is set, in which case the stale one is unlinked and replaced.
  static std::shared_ptr<Segment> create(const std::string& ns, const Table& table, bool replace_stale = false,
                                         mode_t mode = kDefaultSegmentMode);
  static std::shared_ptr<Segment> attach(const std::string& ns);
  static SegmentProbe probe(const std::string& ns);
  // Marks the segment removed (attached processes can see it) and unlinks it; kSegmentNotFound if absent.
  static void remove(const std::string& ns);

  Segment(const Segment&) = delete;
  Segment& operator=(const Segment&) = delete;
  ~Segment();

  const std::string& ns() const noexcept { return ns_; }
  const Table& table() const noexcept { return table_; }
  const SegmentHeader& header() const noexcept { return *reinterpret_cast<const SegmentHeader*>(base_); }
  std::byte* base() const noexcept { return base_; }
  size_t size() const noexcept { return size_; }

  ChannelControl* control(size_t channel) const noexcept {
    return reinterpret_cast<ChannelControl*>(base_ + table_.channels()[channel].offset);
  }
  std::byte* slots(size_t channel) const noexcept {
    return base_ + table_.channels()[channel].offset + sizeof(ChannelControl);
  }

  bool creator_alive() const;
  bool removed() const noexcept;

 private:
  Segment(std::string ns, Table table, std::byte* base, size_t size) noexcept;

  std::string ns_;
  Table table_;
  std::byte* base_;
  size_t size_;
};

}  // namespace ballu::bus
