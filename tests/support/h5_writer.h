// A small HDF5 writer for test fixtures (h5py conventions: variable-length UTF-8 string
// attributes, intermediate groups created on demand). Tests that include it link hdf5::hdf5.
#pragma once

#include <gtest/gtest.h>
#include <hdf5.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

namespace giftprep::testing {

class H5Writer {
 public:
  explicit H5Writer(const std::filesystem::path& path) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    file_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    EXPECT_GE(file_, 0) << path;
    lcpl_ = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl_, 1);
  }
  ~H5Writer() {
    H5Pclose(lcpl_);
    H5Fclose(file_);
  }

  void Group(const std::string& path) {
    if (H5Lexists(file_, path.c_str(), H5P_DEFAULT) > 0) return;
    hid_t g = H5Gcreate2(file_, path.c_str(), lcpl_, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(g, 0) << path;
    H5Gclose(g);
  }

  // h5py style: variable-length UTF-8; `vlen=false` gives a fixed-length ASCII string.
  void StrAttr(const std::string& obj_path, const std::string& name, const std::string& value,
               bool vlen = true) {
    Group(obj_path);
    hid_t obj = H5Oopen(file_, obj_path.c_str(), H5P_DEFAULT);
    hid_t type = H5Tcopy(H5T_C_S1);
    hid_t space = H5Screate(H5S_SCALAR);
    if (vlen) {
      H5Tset_size(type, H5T_VARIABLE);
      H5Tset_cset(type, H5T_CSET_UTF8);
    } else {
      H5Tset_size(type, std::max<size_t>(1, value.size()));
      H5Tset_cset(type, H5T_CSET_ASCII);
      H5Tset_strpad(type, H5T_STR_NULLPAD);
    }
    hid_t attr = H5Acreate2(obj, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(attr, 0) << obj_path << " " << name;
    if (vlen) {
      const char* p = value.c_str();
      H5Awrite(attr, type, &p);
    } else {
      std::string buf = value.empty() ? std::string(1, '\0') : value;
      H5Awrite(attr, type, buf.data());
    }
    H5Aclose(attr);
    H5Sclose(space);
    H5Tclose(type);
    H5Oclose(obj);
  }

  void IntAttr(const std::string& obj_path, const std::string& name, long long value) {
    Group(obj_path);
    hid_t obj = H5Oopen(file_, obj_path.c_str(), H5P_DEFAULT);
    hid_t space = H5Screate(H5S_SCALAR);
    hid_t attr = H5Acreate2(obj, name.c_str(), H5T_STD_I64LE, space, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(attr, H5T_NATIVE_LLONG, &value);
    H5Aclose(attr);
    H5Sclose(space);
    H5Oclose(obj);
  }

  template <typename T>
  void Dataset(const std::string& path, const std::vector<hsize_t>& dims, const std::vector<T>& v,
               hid_t file_type, hid_t mem_type) {
    hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
    hid_t d = H5Dcreate2(file_, path.c_str(), file_type, space, lcpl_, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(d, 0) << path;
    if (!v.empty()) H5Dwrite(d, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    H5Dclose(d);
    H5Sclose(space);
  }
  void F64(const std::string& path, const std::vector<hsize_t>& dims,
           const std::vector<double>& v) {
    Dataset(path, dims, v, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE);
  }
  void F32(const std::string& path, const std::vector<hsize_t>& dims, const std::vector<float>& v) {
    Dataset(path, dims, v, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT);
  }
  void U8(const std::string& path, const std::vector<hsize_t>& dims,
          const std::vector<uint8_t>& v) {
    Dataset(path, dims, v, H5T_STD_U8LE, H5T_NATIVE_UINT8);
  }
  void I64(const std::string& path, const std::vector<hsize_t>& dims,
           const std::vector<long long>& v) {
    Dataset(path, dims, v, H5T_STD_I64LE, H5T_NATIVE_LLONG);
  }

 private:
  hid_t file_ = -1;
  hid_t lcpl_ = -1;
};

}  // namespace giftprep::testing
