#include "ballu/bus/segment.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <new>
#include <thread>

#include "ballu/bus/clock.hpp"
#include "ballu/bus/process_identity.hpp"

namespace ballu::bus {
namespace {

// How long attach() waits for a creator that is still filling the segment in.
constexpr int64_t kInitWaitNs = 2'000'000'000;

std::string errno_text(int err) { return std::strerror(err); }

class Fd {
 public:
  explicit Fd(int fd) noexcept : fd_(fd) {}
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  int get() const noexcept { return fd_; }

 private:
  int fd_;
};

std::string owner_text(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return {};
  char mode[8];
  std::snprintf(mode, sizeof(mode), "%04o", st.st_mode & 07777);
  return " (owner uid " + std::to_string(st.st_uid) + ", gid " + std::to_string(st.st_gid) + ", mode " + mode +
         "; you are uid " + std::to_string(::geteuid()) + ")";
}

Error open_error(int err, const std::string& ns, const std::string& action) {
  const std::string path = Segment::path(ns);
  if (err == ENOENT) {
    return Error(ErrorCode::kSegmentNotFound, "no bus segment " + path + " for namespace '" + ns +
                                                  "' (create it with `ballu-rt bus create " + ns +
                                                  "` or start the supervisor)");
  }
  if (err == EACCES || err == EPERM) {
    return Error(ErrorCode::kPermission,
                 "permission denied to " + action + " " + path + owner_text(path) +
                     ": every process of a bus needs read-write access (run as the same user or group)");
  }
  return Error(ErrorCode::kSystem, "cannot " + action + " " + path + ": " + errno_text(err));
}

void* map(int fd, size_t size, const std::string& ns) {
  void* p = ::mmap(nullptr, size, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  if (p == MAP_FAILED) {
    throw Error(ErrorCode::kSystem, "cannot map " + Segment::path(ns) + ": " + errno_text(errno));
  }
  return p;
}

}  // namespace

std::string Segment::shm_name(const std::string& ns) {
  validate_namespace(ns);
  return "/ballu." + ns;
}

std::string Segment::path(const std::string& ns) { return "/dev/shm/ballu." + ns; }

Segment::Segment(std::string ns, Table table, std::byte* base, size_t size) noexcept
    : ns_(std::move(ns)), table_(std::move(table)), base_(base), size_(size) {}

Segment::~Segment() { ::munmap(base_, size_); }

bool Segment::creator_alive() const { return process_alive(header().creator_pid, header().creator_start_ticks); }

bool Segment::removed() const noexcept { return header().removed_flag() != 0; }

SegmentProbe Segment::probe(const std::string& ns) {
  const std::string name = shm_name(ns);
  SegmentProbe out;
  Fd fd(::shm_open(name.c_str(), O_RDONLY | O_CLOEXEC, 0));
  if (fd.get() < 0) {
    if (errno == ENOENT) return out;
    throw open_error(errno, ns, "open");
  }
  out.exists = true;
  struct stat st {};
  if (::fstat(fd.get(), &st) != 0) throw Error(ErrorCode::kSystem, "cannot stat " + path(ns) + ": " + errno_text(errno));
  out.size = static_cast<uint64_t>(st.st_size);
  out.owner_uid = st.st_uid;
  out.mode = st.st_mode & 07777;
  if (out.size < sizeof(SegmentHeader)) return out;
  void* p = ::mmap(nullptr, sizeof(SegmentHeader), PROT_READ, MAP_SHARED, fd.get(), 0);
  if (p == MAP_FAILED) throw Error(ErrorCode::kSystem, "cannot map " + path(ns) + ": " + errno_text(errno));
  const auto* h = static_cast<const SegmentHeader*>(p);
  out.complete = h->magic.load(std::memory_order_acquire) == kMagic;
  out.creator_pid = h->creator_pid;
  out.creator_alive = process_alive(h->creator_pid, h->creator_start_ticks);
  ::munmap(p, sizeof(SegmentHeader));
  return out;
}

std::shared_ptr<Segment> Segment::create(const std::string& ns, const Table& table, bool replace_stale,
                                         mode_t mode) {
  const std::string name = shm_name(ns);
  int raw = -1;
  for (int attempt = 0; attempt < 2 && raw < 0; ++attempt) {
    raw = ::shm_open(name.c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, mode);
    if (raw >= 0) break;
    if (errno != EEXIST) throw open_error(errno, ns, "create");
    const SegmentProbe p = probe(ns);
    if (!p.exists) continue;  // removed in between: try again
    const bool stale = !p.creator_alive;
    if (stale && replace_stale && attempt == 0) {
      if (::shm_unlink(name.c_str()) != 0 && errno != ENOENT) throw open_error(errno, ns, "remove");
      continue;
    }
    std::string why = stale ? "it is stale: its creator (pid " + std::to_string(p.creator_pid) +
                                  ") is dead; pass replace_stale=True or run `ballu-rt bus remove " + ns + "`"
                            : "its creator (pid " + std::to_string(p.creator_pid) +
                                  ") is alive; attach to it or remove it first";
    throw Error(ErrorCode::kSegmentExists, "bus segment " + path(ns) + " already exists: " + why);
  }
  if (raw < 0) throw Error(ErrorCode::kSegmentExists, "bus segment " + path(ns) + " keeps being re-created");
  Fd fd(raw);
  // From here on, any failure must unlink what we created.
  try {
    if (::fchmod(fd.get(), mode) != 0) {  // the umask must not lock the group out
      throw Error(ErrorCode::kSystem, "cannot chmod " + path(ns) + ": " + errno_text(errno));
    }
    const uint64_t size = table.segment_size();
    if (const int err = ::posix_fallocate(fd.get(), 0, static_cast<off_t>(size)); err != 0) {
      throw Error(ErrorCode::kSystem, "cannot reserve " + std::to_string(size) + " bytes for " + path(ns) + ": " +
                                          errno_text(err) + (err == ENOSPC ? " (is /dev/shm full?)" : ""));
    }
    auto* base = static_cast<std::byte*>(map(fd.get(), size, ns));
    // The memory is zero (fresh tmpfs pages); construct the shared objects in place all the same.
    auto* header = new (base) SegmentHeader{};
    const ProcessIdentity me = ProcessIdentity::self();
    header->creator_pid = me.pid;  // first, so that a concurrent probe can tell who is creating it
    header->creator_start_ticks = me.start_ticks;
    header->layout_version = kLayoutVersion;
    header->header_size = sizeof(SegmentHeader);
    header->schema_hash = table.schema_hash();
    header->total_size = size;
    header->directory_offset = table.directory_offset();
    header->schema_offset = table.schema_offset();
    header->schema_size = table.canonical_text().size();
    header->channel_count = static_cast<uint32_t>(table.channels().size());
    header->created_realtime_ns = realtime_ns();
    header->created_monotonic_ns = monotonic_ns();
    std::strncpy(header->ns, ns.c_str(), sizeof(header->ns) - 1);
    auto* dir = reinterpret_cast<DirectoryEntry*>(base + table.directory_offset());
    for (size_t i = 0; i < table.channels().size(); ++i) {
      const ChannelLayout& ch = table.channels()[i];
      auto* e = new (dir + i) DirectoryEntry{};
      std::strncpy(e->name, ch.spec.name.c_str(), sizeof(e->name) - 1);
      e->kind = static_cast<uint32_t>(ch.spec.kind);
      e->capacity = ch.spec.capacity;
      e->record_size = ch.record_size;
      e->slot_size = ch.slot_size;
      e->slot_count = ch.slot_count;
      e->offset = ch.offset;
      e->size = ch.size;
      new (base + ch.offset) ChannelControl{};
    }
    std::memcpy(base + table.schema_offset(), table.canonical_text().data(), table.canonical_text().size());
    header->magic.store(kMagic, std::memory_order_release);  // last: the segment is complete
    return std::shared_ptr<Segment>(new Segment(ns, table, base, size));
  } catch (...) {
    ::shm_unlink(name.c_str());
    throw;
  }
}

std::shared_ptr<Segment> Segment::attach(const std::string& ns) {
  const std::string name = shm_name(ns);
  Fd fd(::shm_open(name.c_str(), O_RDWR | O_CLOEXEC, 0));
  if (fd.get() < 0) throw open_error(errno, ns, "open");
  const auto corrupt = [&](const std::string& why) {
    return Error(ErrorCode::kCorrupt, path(ns) + " is not a usable ballu-rt bus: " + why +
                                          " (remove it with `ballu-rt bus remove " + ns + "`)");
  };
  const int64_t deadline = monotonic_ns() + kInitWaitNs;
  struct stat st {};
  for (;;) {
    if (::fstat(fd.get(), &st) != 0) throw Error(ErrorCode::kSystem, "cannot stat " + path(ns) + ": " + errno_text(errno));
    if (static_cast<uint64_t>(st.st_size) >= sizeof(SegmentHeader)) {
      void* p = map(fd.get(), sizeof(SegmentHeader), ns);
      const bool complete =
          static_cast<const SegmentHeader*>(p)->magic.load(std::memory_order_acquire) == kMagic;
      const uint64_t magic = static_cast<const SegmentHeader*>(p)->magic.load(std::memory_order_relaxed);
      ::munmap(p, sizeof(SegmentHeader));
      if (complete) break;
      if (magic != 0) throw corrupt("bad magic number");
    }
    if (monotonic_ns() > deadline) throw corrupt("it is incomplete (its creator died while creating it?)");
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  const auto size = static_cast<size_t>(st.st_size);
  auto* base = static_cast<std::byte*>(map(fd.get(), size, ns));
  try {
    const auto& h = *reinterpret_cast<const SegmentHeader*>(base);
    if (h.layout_version != kLayoutVersion) {
      throw Error(ErrorCode::kSchemaMismatch, path(ns) + " has bus layout version " + std::to_string(h.layout_version) +
                                                  ", this ballu-rt uses " + std::to_string(kLayoutVersion));
    }
    if (h.header_size != sizeof(SegmentHeader) || h.total_size != size) {
      throw corrupt("its header does not match its size");
    }
    if (h.schema_offset >= size || h.schema_size > size - h.schema_offset) {
      throw corrupt("its schema text lies outside the segment");
    }
    const std::string_view text(reinterpret_cast<const char*>(base + h.schema_offset), h.schema_size);
    if (fnv1a64(text) != h.schema_hash) throw corrupt("its schema text does not match its schema hash");
    Table table = Table::parse(text);
    if (table.segment_size() != size || table.channels().size() != h.channel_count) {
      throw corrupt("its layout does not match its schema");
    }
    const auto* dir = reinterpret_cast<const DirectoryEntry*>(base + h.directory_offset);
    for (size_t i = 0; i < table.channels().size(); ++i) {
      const ChannelLayout& ch = table.channels()[i];
      if (ch.spec.name != dir[i].name || ch.offset != dir[i].offset || ch.slot_size != dir[i].slot_size) {
        throw corrupt("its channel directory does not match its schema (channel '" + ch.spec.name + "')");
      }
    }
    return std::shared_ptr<Segment>(new Segment(ns, std::move(table), base, size));
  } catch (...) {
    ::munmap(base, size);
    throw;
  }
}

void Segment::remove(const std::string& ns) {
  const std::string name = shm_name(ns);
  {
    Fd fd(::shm_open(name.c_str(), O_RDWR | O_CLOEXEC, 0));
    if (fd.get() >= 0) {
      struct stat st {};
      if (::fstat(fd.get(), &st) == 0 && static_cast<uint64_t>(st.st_size) >= sizeof(SegmentHeader)) {
        void* p = ::mmap(nullptr, sizeof(SegmentHeader), PROT_READ | PROT_WRITE, MAP_SHARED, fd.get(), 0);
        if (p != MAP_FAILED) {
          static_cast<SegmentHeader*>(p)->mark_removed();
          ::munmap(p, sizeof(SegmentHeader));
        }
      }
    }
  }
  if (::shm_unlink(name.c_str()) != 0) throw open_error(errno, ns, "remove");
}

}  // namespace ballu::bus
