#include "ballu/sync/control_client.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>

#include "ballu/bus/clock.hpp"
#include "ballu/bus/error.hpp"
#include "ballu/sync/handshake.hpp"
#include "ballu/sync/key.hpp"
#include "ballu/sync/messages.hpp"
#include "ballu/sync/socket_io.hpp"

namespace ballu::sync {

namespace {

int64_t deadline_after(double s) {
  if (!(s >= 0)) throw LinkError("a timeout is a number of seconds >= 0, got " + std::to_string(s));
  if (s > 1e9) s = 1e9;  // ~30 years: for ever
  return bus::monotonic_ns() + static_cast<int64_t>(std::llround(s * 1e9));
}

}  // namespace

ControlClient::ControlClient(const std::string& host, uint16_t port, const std::string& key_file, double timeout_s)
    : where_(host + ":" + std::to_string(port)) {
  const int64_t deadline = deadline_after(timeout_s);
  Psk psk;
  try {
    psk = load_psk(key_file);
  } catch (const bus::Error& e) {
    throw LinkError(e.what());
  }
  std::string why;
  fd_ = connect_tcp(host, port, timeout_s, why);
  if (fd_ < 0) throw LinkError(why);
  Hello hello;  // no namespace, no channels: a control session
  hello.sessions = session_bit(SessionKind::kControl);
  Handshake hs(Role::kClient, psk, std::move(hello));
  ch_ = run_handshake(fd_, hs, reader_, deadline, nullptr, why);
  if (!ch_) {
    ::close(fd_);
    fd_ = -1;
    throw LinkError(why + " (" + where_ + ")");
  }
  std::vector<std::byte> wire;
  append_frame(wire, ch_->header());
  if (!send_all(fd_, wire.data(), wire.size())) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    throw LinkError("send failed after the handshake (" + where_ + "): " + errno_text(err));
  }
}

ControlClient::~ControlClient() { close(); }

bool ControlClient::closed() const noexcept {
  std::lock_guard lock(send_mutex_);
  return fd_ < 0;
}

void ControlClient::send(std::span<const std::byte> data) {
  std::lock_guard lock(send_mutex_);
  if (fd_ < 0) throw LinkError("the control link is closed");
  std::vector<std::byte> msg, sealed, wire;
  while (!data.empty()) {
    const size_t n = std::min(data.size(), kMaxPlaintext - 1);
    encode_control(msg, MsgType::kControl, data.first(n));
    data = data.subspan(n);
    if (ch_->seal(msg, sealed) != ChannelStatus::kOk) throw LinkError("seal failed: " + ch_->seal_error());
    wire.clear();
    append_frame(wire, sealed);
    if (!send_all(fd_, wire.data(), wire.size())) {
      throw LinkError("the connection to the daemon broke (" + where_ + "): " + errno_text(errno));
    }
  }
}

void ControlClient::drain() {
  std::vector<std::byte> plain;
  while (!end_ && error_.empty()) {
    auto frame = reader_.pop();
    if (!frame) return;
    const ChannelStatus st = ch_->open(*frame, plain);
    if (st == ChannelStatus::kHeader) {
      have_header_ = true;
      continue;
    }
    if (!have_header_ || (st != ChannelStatus::kOk && st != ChannelStatus::kFinal)) {
      error_ = "refused a frame from the daemon: " + std::string(channel_status_name(st)) +
               (ch_->open_error().empty() ? "" : ": " + ch_->open_error());
      return;
    }
    Msg m;
    const MsgStatus ms = parse(plain, m);
    if (ms != MsgStatus::kOk) {
      error_ = std::string("refused a message from the daemon: ") + to_string(ms);
      return;
    }
    switch (m.type) {
      case MsgType::kControl:
        pending_.insert(pending_.end(), m.payload.begin(), m.payload.end());
        break;
      case MsgType::kControlError:
        error_.assign(reinterpret_cast<const char*>(m.payload.data()), m.payload.size());
        if (error_.empty()) error_ = "the daemon ended the control session with an error";
        return;
      case MsgType::kControlEnd:
        end_ = true;
        return;
      case MsgType::kPing:
      case MsgType::kPong:
        break;  // not sent on control sessions today; harmless
      default:
        error_ = "the daemon sent a mirror message on a control session";
        return;
    }
    if (st == ChannelStatus::kFinal) {
      end_ = true;
      return;
    }
  }
}

std::optional<std::vector<std::byte>> ControlClient::recv(double timeout_s) {
  std::lock_guard lock(recv_mutex_);
  const int64_t deadline = deadline_after(timeout_s);
  std::vector<std::byte> buf(64 * 1024);
  for (;;) {
    drain();
    if (!pending_.empty()) {
      std::vector<std::byte> out;
      out.swap(pending_);
      return out;
    }
    if (!error_.empty()) throw LinkError(error_);
    if (end_) return std::vector<std::byte>{};
    if (fd_ < 0) throw LinkError("the control link is closed");
    // Poll even when the deadline has passed (a timeout of 0 still reads what is already there).
    const int64_t left = std::max<int64_t>(0, deadline - bus::monotonic_ns());
    pollfd p{fd_, POLLIN, 0};
    const int r = ::poll(&p, 1, static_cast<int>(std::min<int64_t>((left + 999'999) / 1'000'000, 100)));
    if (r < 0 && errno != EINTR) throw LinkError("waiting for the daemon failed: " + errno_text(errno));
    if (r <= 0) {
      if (bus::monotonic_ns() >= deadline) return std::nullopt;
      continue;
    }
    const ssize_t n = ::recv(fd_, buf.data(), buf.size(), 0);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw LinkError("the connection to the daemon broke (" + where_ + "): " + errno_text(errno));
    if (n == 0) {
      error_ = "the daemon closed the connection (" + where_ + ")" +
               (reader_.truncated_at_eof() ? " in the middle of a frame" : "");
      throw LinkError(error_);
    }
    if (reader_.push({buf.data(), static_cast<size_t>(n)}) != FrameStatus::kOk) {
      error_ = "refused the daemon's stream: " + reader_.error();
      throw LinkError(error_);
    }
  }
}

void ControlClient::close() noexcept {
  std::lock_guard send_lock(send_mutex_);
  if (fd_ < 0) return;
  try {
    std::vector<std::byte> msg{static_cast<std::byte>(MsgType::kControlEnd)}, sealed, wire;
    if (ch_ && ch_->seal(msg, sealed, /*final=*/true) == ChannelStatus::kOk) {
      append_frame(wire, sealed);
      (void)send_all(fd_, wire.data(), wire.size());
    }
  } catch (...) {  // out of memory: the close below still happens
  }
  ::shutdown(fd_, SHUT_RDWR);  // wakes a recv() in another thread
  std::lock_guard recv_lock(recv_mutex_);
  ::close(fd_);
  fd_ = -1;
}

}  // namespace ballu::sync
