// Python binding of the sync link's client end and its parsers (ballu_rt._core.sync).
//
// ControlLink: the client end of a control session (control_client.hpp), for the CLI's `--host ROBOT`
// commands; every blocking call releases the GIL and wakes every 100 ms to run Python's signal handlers (Ctrl-C
// interrupts a recv). Errors are LinkError (a RuntimeError) with the daemon's or the network's reason; a recv
// that times out raises TimeoutError.
//
// The parsers (parse_frame_stream, parse_hello, parse_message) and their encoders are bound for the
// property-based tests (tests/sync/test_fuzz_parsers.py): a parser returns a status and an error text for any
// bytes, never raises for its input.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include "ballu/bus/clock.hpp"
#include "ballu/sync/control_client.hpp"
#include "ballu/sync/frame.hpp"
#include "ballu/sync/handshake.hpp"
#include "ballu/sync/messages.hpp"

namespace py = pybind11;
using namespace ballu::sync;

namespace {

std::span<const std::byte> view(const py::bytes& b) {
  char* data = nullptr;
  py::ssize_t n = 0;
  PyBytes_AsStringAndSize(b.ptr(), &data, &n);
  return {reinterpret_cast<const std::byte*>(data), static_cast<size_t>(n)};
}

py::bytes to_bytes(std::span<const std::byte> b) {
  return py::bytes(reinterpret_cast<const char*>(b.data()), b.size());
}

double checked_timeout(double t, const char* what) {
  if (std::isnan(t) || t < 0) throw py::value_error(std::string(what) + " must be a number of seconds >= 0");
  return t;
}

class ControlLink {
 public:
  ControlLink(const std::string& host, int port, const std::string& key_file, double timeout_s) {
    if (port <= 0 || port > 65535) throw py::value_error("port must be 1..65535, got " + std::to_string(port));
    checked_timeout(timeout_s, "timeout_s");
    py::gil_scoped_release release;
    client_.emplace(host, static_cast<uint16_t>(port), key_file, timeout_s);
  }

  void send(const py::bytes& data) {
    const auto v = view(data);
    ControlClient& c = client();
    py::gil_scoped_release release;
    c.send(v);
  }

  py::bytes recv(double timeout_s) {
    checked_timeout(timeout_s, "timeout_s");
    ControlClient& c = client();
    const int64_t deadline = timeout_s > 1e9 ? INT64_MAX
                                             : ballu::bus::monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
    for (;;) {
      const int64_t left = deadline - ballu::bus::monotonic_ns();
      const double slice = std::clamp(static_cast<double>(left) * 1e-9, 0.0, 0.1);
      std::optional<std::vector<std::byte>> got;
      {
        py::gil_scoped_release release;
        got = c.recv(slice);
      }
      if (got) return to_bytes(*got);
      if (PyErr_CheckSignals() != 0) throw py::error_already_set();
      if (ballu::bus::monotonic_ns() >= deadline) {
        PyErr_SetString(PyExc_TimeoutError, ("nothing from the daemon within " + std::to_string(timeout_s) + " s").c_str());
        throw py::error_already_set();
      }
    }
  }

  void close() {
    if (!client_) return;
    py::gil_scoped_release release;
    client_->close();
  }

  bool closed() const { return !client_ || client_->closed(); }

 private:
  ControlClient& client() {
    if (!client_) throw LinkError("the control link is closed");
    return *client_;
  }
  std::optional<ControlClient> client_;
};

const char* frame_status(FrameStatus s) {
  switch (s) {
    case FrameStatus::kOk: return "ok";
    case FrameStatus::kOversized: return "oversized";
    case FrameStatus::kEmpty: return "empty";
  }
  return "?";
}

py::dict hello_dict(const Hello& h) {
  py::dict d;
  d["version"] = h.version;
  d["role"] = static_cast<int>(h.role);
  d["sessions"] = h.sessions;
  d["nonce"] = py::bytes(reinterpret_cast<const char*>(h.nonce.data()), h.nonce.size());
  d["kx_public"] = py::bytes(reinterpret_cast<const char*>(h.kx_public.data()), h.kx_public.size());
  d["bus_epoch"] = h.bus_epoch;
  d["namespace"] = h.ns;
  py::list channels;
  for (const auto& c : h.channels) channels.append(py::make_tuple(c.name, py::bytes(c.canonical_text)));
  d["channels"] = channels;
  return d;
}

template <size_t N>
void fill(std::array<uint8_t, N>& out, const py::bytes& b, const char* what) {
  const auto v = view(b);
  if (v.size() != N) throw py::value_error(std::string(what) + " must be " + std::to_string(N) + " bytes");
  std::memcpy(out.data(), v.data(), N);
}

Hello hello_from(const py::dict& d) {
  Hello h;
  h.version = d.contains("version") ? d["version"].cast<uint16_t>() : kProtocolVersion;
  const int role = d["role"].cast<int>();
  if (role != 1 && role != 2) throw py::value_error("role must be 1 (client) or 2 (server)");
  h.role = static_cast<Role>(role);
  h.sessions = d["sessions"].cast<uint8_t>();
  fill(h.nonce, d["nonce"].cast<py::bytes>(), "nonce");
  fill(h.kx_public, d["kx_public"].cast<py::bytes>(), "kx_public");
  h.bus_epoch = d["bus_epoch"].cast<uint64_t>();
  h.ns = d["namespace"].cast<std::string>();
  for (const auto& item : d["channels"].cast<py::list>()) {
    const auto t = item.cast<py::tuple>();
    h.channels.push_back({t[0].cast<std::string>(), t[1].cast<std::string>()});
  }
  return h;
}

const char* msg_type_name(MsgType t) {
  switch (t) {
    case MsgType::kData: return "data";
    case MsgType::kAck: return "ack";
    case MsgType::kResume: return "resume";
    case MsgType::kPing: return "ping";
    case MsgType::kPong: return "pong";
    case MsgType::kControl: return "control";
    case MsgType::kControlError: return "control_error";
    case MsgType::kControlEnd: return "control_end";
  }
  return "?";
}

}  // namespace

void bind_sync(py::module_& m) {
  static py::exception<LinkError> link_error(m, "LinkError", PyExc_RuntimeError);
  link_error.doc() = "A control link failed: the daemon's or the network's reason is the message.";
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const LinkError& e) {
      PyErr_SetString(link_error.ptr(), e.what());
    }
  });

  py::class_<ControlLink>(m, "ControlLink",
                          "The client end of a control session: a byte tunnel to the robot's agent through "
                          "ballu-syncd's authenticated, encrypted link (control_client.hpp).")
      .def(py::init<const std::string&, int, const std::string&, double>(), py::arg("host"), py::arg("port"),
           py::arg("key_file"), py::arg("timeout_s") = 5.0,
           "Connects (TCP_NODELAY) and handshakes as a control client within timeout_s; raises LinkError.")
      .def("send", &ControlLink::send, py::arg("data"), "Sends bytes to the agent; raises LinkError.")
      .def("recv", &ControlLink::recv, py::arg("timeout_s"),
           "The bytes that arrived (at least 1), b'' once the agent closed its end; TimeoutError after timeout_s; "
           "LinkError for the daemon's error or a broken link.")
      .def("close", &ControlLink::close, "Ends the session (idempotent).")
      .def_property_readonly("closed", &ControlLink::closed)
      .def("__enter__", [](py::object self) { return self; })
      .def("__exit__", [](ControlLink& self, py::object, py::object, py::object) {
        self.close();
        return false;
      });

  m.attr("PROTOCOL_VERSION") = kProtocolVersion;
  m.attr("MAX_FRAME") = kMaxFrame;
  m.attr("MAX_HELLO_BYTES") = kMaxHelloBytes;

  m.def("parse_frame_stream", [](const py::bytes& data, size_t max_frame, bool allow_empty, size_t chunk) {
    auto v = view(data);
    FrameReader r(max_frame, allow_empty);
    py::list frames;
    FrameStatus st = FrameStatus::kOk;
    {
      if (chunk == 0) chunk = v.size() == 0 ? 1 : v.size();
      while (!v.empty()) {
        const size_t k = std::min(chunk, v.size());
        st = r.push(v.first(k));
        v = v.subspan(k);
      }
    }
    while (auto f = r.pop()) frames.append(to_bytes(*f));
    py::dict d;
    d["status"] = frame_status(r.status());
    d["error"] = r.error();
    d["frames"] = frames;
    d["truncated"] = r.truncated_at_eof();
    (void)st;
    return d;
  }, py::arg("data"), py::arg("max_frame") = kMaxFrame, py::arg("allow_empty") = false, py::arg("chunk") = 0,
     "FrameReader fed `data` in pieces of `chunk` bytes (0: at once): {status, error, frames, truncated}.");
  m.def("encode_frames", [](const py::list& payloads) {
    std::vector<std::byte> out;
    for (const auto& p : payloads) append_frame(out, view(p.cast<py::bytes>()));
    return to_bytes(out);
  }, py::arg("payloads"));

  m.def("parse_hello", [](const py::bytes& data) {
    const HelloParse p = parse_hello(view(data));
    py::dict d;
    d["status"] = p.status == HelloStatus::kOk ? "ok" : p.status == HelloStatus::kVersionMismatch ? "version" : "malformed";
    d["error"] = p.error;
    d["hello"] = p.ok() ? py::object(hello_dict(p.hello)) : py::object(py::none());
    return d;
  }, py::arg("data"), "{status: ok|malformed|version, error, hello: dict or None}; never raises for its input.");
  m.def("encode_hello", [](const py::dict& d) { return to_bytes(encode_hello(hello_from(d))); }, py::arg("hello"),
        "The HELLO of a dict as parse_hello returns; raises InvalidInput for one the parser would refuse.");

  m.def("parse_message", [](const py::bytes& data) {
    Msg msg;
    const MsgStatus s = parse(view(data), msg);
    py::dict d;
    d["status"] = s == MsgStatus::kOk ? "ok" : to_string(s);
    if (s != MsgStatus::kOk) return d;
    d["type"] = msg_type_name(msg.type);
    switch (msg.type) {
      case MsgType::kData: {
        d["channel"] = msg.data.channel;
        d["kind"] = msg.data.kind;
        d["first_seq"] = msg.data.first_seq;
        d["record_size"] = msg.data.record_size;
        py::list t, recs;
        for (uint32_t i = 0; i < msg.data.count; ++i) {
          t.append(msg.data.t_ns(i));
          recs.append(to_bytes({msg.data.record(i), msg.data.record_size}));
        }
        d["t_ns"] = t;
        d["records"] = recs;
        break;
      }
      case MsgType::kAck:
      case MsgType::kResume:
        d["channel"] = msg.channel;
        d["seq"] = msg.seq;
        break;
      case MsgType::kPing: d["t_send"] = msg.t_send; break;
      case MsgType::kPong:
        d["t_send"] = msg.t_send;
        d["t_peer"] = msg.t_peer;
        break;
      case MsgType::kControl:
      case MsgType::kControlError: d["payload"] = to_bytes(msg.payload); break;
      case MsgType::kControlEnd: break;
    }
    return d;
  }, py::arg("data"), "{status ('ok' or the reason), type, fields...}; never raises for its input.");
  m.def("encode_data", [](uint16_t channel, uint8_t kind, uint64_t first_seq, const py::list& records,
                          const std::vector<int64_t>& t_ns) {
    if (records.empty() || records.size() != t_ns.size()) throw py::value_error("one t_ns per record, at least one");
    std::vector<std::byte> flat;
    size_t size = 0;
    for (const auto& r : records) {
      const auto v = view(r.cast<py::bytes>());
      if (size == 0) size = v.size();
      if (v.size() != size || size == 0) throw py::value_error("records must be of one non-zero size");
      flat.insert(flat.end(), v.begin(), v.end());
    }
    std::vector<std::byte> out;
    encode_data(out, channel, kind, first_seq, static_cast<uint32_t>(records.size()), static_cast<uint32_t>(size),
                flat.data(), t_ns.data());
    return to_bytes(out);
  });
  m.def("encode_seq", [](const std::string& type, uint16_t channel, uint64_t seq) {
    if (type != "ack" && type != "resume") throw py::value_error("type is 'ack' or 'resume'");
    std::vector<std::byte> out;
    encode_seq(out, type == "ack" ? MsgType::kAck : MsgType::kResume, channel, seq);
    return to_bytes(out);
  });
  m.def("encode_ping", [](int64_t t) {
    std::vector<std::byte> out;
    encode_ping(out, t);
    return to_bytes(out);
  });
  m.def("encode_pong", [](int64_t t, int64_t peer) {
    std::vector<std::byte> out;
    encode_pong(out, t, peer);
    return to_bytes(out);
  });
  m.def("encode_control", [](const std::string& type, const py::bytes& data) {
    std::vector<std::byte> out;
    if (type == "control") {
      encode_control(out, MsgType::kControl, view(data));
    } else if (type == "control_error") {
      encode_control(out, MsgType::kControlError, view(data));
    } else if (type == "control_end") {
      out.assign(1, static_cast<std::byte>(MsgType::kControlEnd));
    } else {
      throw py::value_error("type is 'control', 'control_error' or 'control_end'");
    }
    return to_bytes(out);
  });
}
