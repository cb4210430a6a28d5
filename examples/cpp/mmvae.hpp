// A C++17 RAII wrapper over libmmvae: mmvae::Model and mmvae::Session own their handles and
// turn error codes into mmvae::Error exceptions. Header-only; link with -lmmvae.
//
// Exceptions are thrown only on failure; the success path of Session::generate allocates
// nothing when given a caller-owned buffer (the std::vector overload allocates its result).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "mmvae.h"

namespace mmvae {

class Error : public std::runtime_error {
  public:
    Error(mmvae_result code, const std::string &what) : std::runtime_error(what), code_(code) {}
    mmvae_result code() const noexcept { return code_; }

  private:
    mmvae_result code_;
};

inline void check(mmvae_result r, const char *call) {
    if (r == MMVAE_RESULT_OK) return;
    char msg[512] = {0};
    mmvae_last_error_message(msg, sizeof msg, nullptr);
    throw Error(r, std::string(call) + ": " + mmvae_result_name(r) + ": " + msg);
}

/// Throws unless the loaded library implements the ABI of the header this was compiled with.
inline void check_abi() {
    if (mmvae_abi_version() != MMVAE_ABI_VERSION)
        throw Error(MMVAE_RESULT_UNSUPPORTED_VERSION,
                    "libmmvae implements ABI " + std::to_string(mmvae_abi_version()) +
                        ", this program was compiled against ABI " +
                        std::to_string(MMVAE_ABI_VERSION));
}

class Model {
  public:
    static Model from_file(const std::string &path) {
        check_abi();
        mmvae_model *m = nullptr;
        check(mmvae_model_load_file(path.c_str(), &m), "mmvae_model_load_file");
        return Model(m);
    }
    static Model from_buffer(const std::vector<std::uint8_t> &bytes) {
        check_abi();
        mmvae_model *m = nullptr;
        check(mmvae_model_load_buffer(bytes.data(), bytes.size(), &m), "mmvae_model_load_buffer");
        return Model(m);
    }
    Model(Model &&o) noexcept : m_(std::exchange(o.m_, nullptr)) {}
    Model &operator=(Model &&o) noexcept {
        std::swap(m_, o.m_);
        return *this;
    }
    Model(const Model &) = delete;
    Model &operator=(const Model &) = delete;
    ~Model() { mmvae_model_free(m_); }

    mmvae_model_info info() const {
        mmvae_model_info i{};
        check(mmvae_model_info_get(m_, &i), "mmvae_model_info_get");
        return i;
    }
    std::vector<std::uint32_t> tokenize(const std::string &text) const {
        std::vector<std::uint32_t> ids(info().max_tokens + 1);
        std::size_t n = 0;
        check(mmvae_model_tokenize(m_, text.c_str(), ids.data(), ids.size(), &n),
              "mmvae_model_tokenize");
        ids.resize(n);
        return ids;
    }
    std::string word(std::uint32_t id) const {
        char buf[64];
        check(mmvae_model_word(m_, id, buf, sizeof buf, nullptr), "mmvae_model_word");
        return buf;
    }
    const mmvae_model *get() const noexcept { return m_; }

  private:
    explicit Model(mmvae_model *m) : m_(m) {}
    mmvae_model *m_;
};

class Session {
  public:
    explicit Session(const Model &model) : info_(model.info()) {
        check(mmvae_session_new(model.get(), &s_), "mmvae_session_new");
    }
    Session(Session &&o) noexcept : s_(std::exchange(o.s_, nullptr)), info_(o.info_) {}
    Session(const Session &) = delete;
    Session &operator=(const Session &) = delete;
    ~Session() { mmvae_session_free(s_); }

    std::size_t workspace_bytes() const {
        std::size_t n = 0;
        check(mmvae_session_workspace_bytes(s_, &n), "mmvae_session_workspace_bytes");
        return n;
    }
    /// Steps written into `out` (max_steps * step_dim floats).
    std::size_t generate(const std::vector<std::uint8_t> &image,
                         const std::vector<std::uint32_t> &tokens, float *out,
                         std::size_t capacity) {
        std::size_t steps = 0;
        check(mmvae_session_generate(s_, image.data(), image.size(), tokens.data(), tokens.size(),
                                     nullptr, out, capacity, &steps),
              "mmvae_session_generate");
        return steps;
    }
    std::vector<float> generate(const std::vector<std::uint8_t> &image,
                                const std::vector<std::uint32_t> &tokens) {
        std::vector<float> out(info_.max_steps * info_.step_dim);
        out.resize(generate(image, tokens, out.data(), out.size()) * info_.step_dim);
        return out;
    }
    std::vector<std::uint32_t> caption(const std::vector<float> &trajectory,
                                       const std::vector<std::uint8_t> &image) {
        std::vector<std::uint32_t> ids(info_.max_tokens);
        std::size_t n = 0;
        check(mmvae_session_caption(s_, trajectory.data(), trajectory.size() / info_.step_dim,
                                    image.data(), image.size(), ids.data(), ids.size(), &n),
              "mmvae_session_caption");
        ids.resize(n);
        return ids;
    }

  private:
    mmvae_session *s_ = nullptr;
    mmvae_model_info info_;
};

}  // namespace mmvae
