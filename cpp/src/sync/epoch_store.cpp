#include "ballu/sync/epoch_store.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <dirent.h>
#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "ballu/bus/segment.hpp"
#include "ballu/sync/socket_io.hpp"

namespace ballu::sync {

namespace {
uint64_t mix(uint64_t h, uint64_t v) {  // splitmix64 of h ^ v
  uint64_t z = h ^ (v + 0x9e3779b97f4a7c15ULL + (h << 6) + (h >> 2));
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
constexpr const char* kMagic = "ballu-sync-epochs";
}  // namespace

uint64_t bus_epoch(const bus::Bus& b) {
  const auto h = b.segment()->header_copy();
  uint64_t e = mix(0x42414c4c55ULL, static_cast<uint64_t>(h.created_realtime_ns));
  e = mix(e, static_cast<uint64_t>(h.created_monotonic_ns));
  e = mix(e, static_cast<uint64_t>(static_cast<uint32_t>(h.creator_pid)));
  e = mix(e, h.creator_start_ticks);
  e = mix(e, h.schema_hash);
  return e == 0 ? 1 : e;
}

EpochStore::EpochStore(std::string path, uint64_t own_epoch) : path_(std::move(path)), own_(own_epoch) {
  std::ifstream in(path_);
  std::string magic;
  int version = 0;
  uint64_t own = 0;
  if (!(in >> magic >> version >> own) || magic != kMagic || version != 1 || own != own_) return;
  std::string channel;
  Entry e;
  while (in >> channel >> e.peer_epoch >> e.base) entries_[channel] = e;
}

std::optional<EpochStore::Entry> EpochStore::get(const std::string& channel) const {
  const auto it = entries_.find(channel);
  if (it == entries_.end()) return std::nullopt;
  return it->second;
}

std::string EpochStore::put(const std::string& channel, Entry entry) {
  entries_[channel] = entry;
  if (path_.empty()) return "";
  std::ostringstream out;
  out << kMagic << " 1 " << own_ << "\n";
  for (const auto& [name, e] : entries_) out << name << " " << e.peer_epoch << " " << e.base << "\n";
  const std::string text = out.str();
  const std::string tmp = path_ + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return "cannot write " + tmp + ": " + errno_text(errno);
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t k = ::write(fd, text.data() + done, text.size() - done);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) {
      const int err = errno;
      ::close(fd);
      return "cannot write " + tmp + ": " + errno_text(err);
    }
    done += static_cast<size_t>(k);
  }
  ::close(fd);
  if (std::rename(tmp.c_str(), path_.c_str()) != 0) return "cannot rename " + tmp + ": " + errno_text(errno);
  return "";
}

void EpochStore::remove_orphans() {
  DIR* d = ::opendir("/dev/shm");
  if (d == nullptr) return;
  const std::string prefix = "ballu-sync.", suffix = ".epochs";
  while (const dirent* e = ::readdir(d)) {
    const std::string name = e->d_name;
    if (name.size() <= prefix.size() + suffix.size() || name.compare(0, prefix.size(), prefix) != 0 ||
        name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0) {
      continue;
    }
    const std::string rest = name.substr(prefix.size());  // <ns>.<name>.epochs: a namespace has no '.'
    const std::string ns = rest.substr(0, rest.find('.'));
    struct stat st{};
    if (!ns.empty() && ::stat(bus::Segment::path(ns).c_str(), &st) != 0 && errno == ENOENT) {
      ::unlink(("/dev/shm/" + name).c_str());
    }
  }
  ::closedir(d);
}

std::string EpochStore::default_path(const std::string& ns, const std::string& name) {
  return "/dev/shm/ballu-sync." + ns + "." + name + ".epochs";
}

}  // namespace ballu::sync
