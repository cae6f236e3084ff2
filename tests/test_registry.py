import pytest

from vprbench.errors import RegistryError
from vprbench.registry import Registry, import_reference


class Plugin:
    pass


def test_register_get_and_names():
    reg = Registry("thing")

    @reg.register("alpha")
    class Alpha:
        pass

    reg.register("beta", Plugin)
    assert reg.get("alpha") is Alpha
    assert reg.get("beta") is Plugin
    assert reg.names() == ["alpha", "beta"]
    assert "alpha" in reg and "gamma" not in reg


def test_lazy_entry_is_imported_on_first_use():
    reg = Registry("thing")
    reg.register("lazy", "tests.test_registry:Plugin")
    assert reg.get("lazy") is Plugin


def test_module_attr_reference_resolves_without_registration():
    reg = Registry("thing")
    assert reg.get("tests.test_registry:Plugin") is Plugin


def test_unknown_name_suggests_close_match():
    reg = Registry("describer")
    reg.register("fourier", Plugin)
    with pytest.raises(RegistryError, match="unknown describer 'fourir'; did you mean 'fourier'"):
        reg.get("fourir")


def test_name_collision_is_an_error():
    reg = Registry("thing")
    reg.register("a", Plugin)
    reg.register("a", Plugin)  # the same object again is harmless
    with pytest.raises(RegistryError, match="already registered"):
        reg.register("a", object)


@pytest.mark.parametrize(
    "ref, message",
    [
        ("nomodule_xyz:attr", "cannot import module"),
        ("tests.test_registry:Missing", "has no attribute"),
        ("justaname", "not a 'module:attr'"),
    ],
)
def test_bad_references(ref, message):
    with pytest.raises(RegistryError, match=message):
        import_reference(ref)


def test_a_mistyped_class_of_a_plugin_module_gets_a_did_you_mean():
    from vprbench.describe import DESCRIBERS

    with pytest.raises(
        RegistryError, match=r"no attribute 'DegradableRw'; did you mean 'DegradableRaw'\?"
    ):
        DESCRIBERS.get("tests.plugins:DegradableRw")


def test_module_of_names_where_an_entry_comes_from_without_importing_it():
    from torch import nn

    from vprbench.registry import Registry

    registry = Registry("thing")

    def factory():  # a loss factory registered by a plug-in's decorator
        return nn.ReLU()

    registry.register("factory", factory)
    registry.register("instance", nn.ReLU())
    registry.register("lazy", "somewhere.not_imported:Thing")
    assert registry.module_of("factory") == __name__  # its module, not 'builtins'
    assert registry.module_of("instance") == nn.ReLU.__module__
    assert registry.module_of("lazy") == "somewhere.not_imported"
    assert registry.module_of("pkg.mod:Attr") == "pkg.mod"
