#include "batch_env/mujoco_batch.hpp"

#include <cstdlib>
#include <mutex>

namespace mas::env {

namespace {

void throw_mujoco_error(const char* message) {
  throw MujocoError(std::string("MuJoCo: ") + message);
}
void ignore_mujoco_warning(const char*) {}

// Owns an mjVFS (about 2 MB, so it lives on the heap).
struct Vfs {
  Vfs() { mj_defaultVFS(vfs.get()); }
  ~Vfs() { mj_deleteVFS(vfs.get()); }
  Vfs(const Vfs&) = delete;
  Vfs& operator=(const Vfs&) = delete;
  std::unique_ptr<mjVFS> vfs = std::make_unique<mjVFS>();
};

// mj_loadXML keeps global parser state: one load at a time in the process.
std::mutex& load_mutex() {
  static std::mutex m;
  return m;
}

mjModel* load_xml(const std::string& file, const mjVFS* vfs, const std::string& what) {
  install_mujoco_handlers();
  char error[1024] = "";
  mjModel* m = nullptr;
  {
    std::lock_guard lock(load_mutex());
    m = mj_loadXML(file.c_str(), vfs, error, sizeof error);
  }
  if (!m) throw MujocoError("MuJoCo could not load " + what + ": " + error);
  return m;
}

}  // namespace

void install_mujoco_handlers() {
  static std::once_flag once;
  std::call_once(once, [] {
    mju_user_error = throw_mujoco_error;
    mju_user_warning = ignore_mujoco_warning;
  });
}

std::filesystem::path model_dir() {
  if (const char* dir = std::getenv("MAS_MODEL_DIR"); dir && *dir) return dir;
  return MAS_DEFAULT_MODEL_DIR;
}

MujocoModel MujocoModel::from_file(const std::filesystem::path& path) {
  if (!std::filesystem::is_regular_file(path))
    throw MujocoError("MuJoCo model " + path.string() + " does not exist (set MAS_MODEL_DIR?)");
  MujocoModel model(load_xml(path.string(), nullptr, path.string()));
  model.files_ = {std::filesystem::absolute(path)};
  return model;
}

MujocoModel MujocoModel::from_string(std::string_view xml, const std::string& name) {
  install_mujoco_handlers();  // before any MuJoCo call: the default handler exits
  if (xml.empty()) throw MujocoError("MuJoCo model " + name + " (from memory) is empty");
  Vfs vfs;
  if (mj_makeEmptyFileVFS(vfs.vfs.get(), name.c_str(), static_cast<int>(xml.size())) != 0)
    throw MujocoError("MuJoCo's virtual file system refused " + name);
  const int slot = mj_findFileVFS(vfs.vfs.get(), name.c_str());
  std::memcpy(vfs.vfs->filedata[slot], xml.data(), xml.size());
  return MujocoModel(load_xml(name, vfs.vfs.get(), name + " (from memory)"));
}

MujocoBatch::MujocoBatch(MujocoModel model, std::size_t num_agents) : model_(std::move(model)) {
  if (num_agents == 0 || num_agents > (std::size_t{1} << 20))
    throw std::invalid_argument("mujoco: num_agents must be in [1, 2^20], got " +
                                std::to_string(num_agents));
  install_mujoco_handlers();
  data_.reserve(num_agents);
  for (std::size_t i = 0; i < num_agents; ++i) {
    mjData* d = mj_makeData(model_.get());
    if (!d) throw MujocoError("MuJoCo could not allocate mjData for agent " + std::to_string(i));
    data_.emplace_back(d);
  }
}

std::size_t MujocoBatch::bytes_per_agent() const {
  const mjData* d = data_.front().get();
  return sizeof(mjData) + static_cast<std::size_t>(d->nbuffer) +
         static_cast<std::size_t>(d->nstack) * sizeof(mjtNum);
}

bool MujocoBatch::advance(mjData* d, int substeps) const {
  const mjModel* m = model_.get();
  std::memset(d->warning, 0, sizeof d->warning);
  try {
    for (int s = 0; s < substeps; ++s)
      mj_step(m, d);
  } catch (const MujocoError&) {
    return false;
  }
  for (const mjWarningStat& w : d->warning)
    if (w.number != 0) return false;
  for (int i = 0; i < m->nq; ++i)
    if (!std::isfinite(d->qpos[i])) return false;
  for (int i = 0; i < m->nv; ++i)
    if (!std::isfinite(d->qvel[i])) return false;
  return true;
}

std::size_t MujocoBatch::state_width() const {
  const mjModel* m = model_.get();
  return 1 + static_cast<std::size_t>(m->nq + 2 * m->nv + m->na + m->nu);
}

namespace {
// Calls f(pointer, count) for each array of one agent's carried state, in the staging order.
template <class F>
void for_each_carried(const mjModel* m, mjData* d, F&& f) {
  f(&d->time, 1);
  f(d->qpos, m->nq);
  f(d->qvel, m->nv);
  f(d->act, m->na);
  f(d->ctrl, m->nu);
  f(d->qacc_warmstart, m->nv);
}
}  // namespace

std::vector<StateArray> MujocoBatch::state() {
  const std::size_t width = state_width();
  staging_.resize(num_agents() * width);
  for (std::size_t i = 0; i < num_agents(); ++i) {
    double* out = staging_.data() + i * width;
    for_each_carried(model(), data(i),
                     [&](const mjtNum* p, int count) { out = std::copy(p, p + count, out); });
  }
  return {{"mujoco.carried", std::span<double>(staging_)}};
}

void MujocoBatch::state_loaded() {
  const std::size_t width = state_width();
  if (staging_.size() != num_agents() * width)
    throw std::logic_error("MujocoBatch::state_loaded without a state() call to load into");
  const mjModel* m = model();
  for (std::size_t i = 0; i < num_agents(); ++i) {
    mjData* d = data(i);
    const double* in = staging_.data() + i * width;
    for_each_carried(m, d, [&](mjtNum* p, int count) {
      std::copy(in, in + count, p);
      in += count;
    });
    // The kinematics a step leaves behind, for tasks that read them before stepping (Reach's
    // IK). Not mj_forward: its constraint solver overwrites qacc_warmstart.
    mj_kinematics(m, d);
    mj_comPos(m, d);
  }
}

}  // namespace mas::env
